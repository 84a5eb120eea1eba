"""The runner: a scenario in, a finished recording and a result out (:mod:`.run`), with the
hardware, emulator and replay sources of a run (:mod:`.hil`), checkpoints taken during a run and
a run resumed from one (:mod:`.checkpoints`), forks of a recorded run (:mod:`.fork`).
"""
