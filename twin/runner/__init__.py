"""The runner: a scenario in, a finished recording and a result out (:mod:`.run`), with the
hardware, emulator and replay sources of a run (:mod:`.hil`).
"""
