"""Recordings: writing a run to MCAP (:mod:`.recorder`), reading it back, also when its writer died
(:mod:`.reader`), the Foxglove views in a recording or served live (:mod:`.foxglove`) and their
messages packed without the SDK (:mod:`.foxglove_wire`), protobuf decoding of those channels
(:mod:`.protobuf`), ROS bags imported as recordings (:mod:`.ros_import`), checkpoints as
attachments of a recording (:mod:`.checkpoints`).
"""
