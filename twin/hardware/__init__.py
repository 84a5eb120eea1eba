"""Hardware and real time: where a component's samples come from and the adapter interface of a
device (:mod:`.sources`), ticks paced to the wall clock with every deadline miss recorded
(:mod:`.realtime`), device emulators in their own process fed the truth (:mod:`.emulation`).
"""
