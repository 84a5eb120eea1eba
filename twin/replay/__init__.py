"""Working with recorded sessions: replaying a recording onto the bus (:mod:`.bus_replay`),
counterfactuals, i.e. another service on the recorded inputs (:mod:`.reestimate`) or the run again
with a service swapped (:mod:`.resimulate`), both through :mod:`.swaps`, and reports with plots
(:mod:`.report`).
"""
