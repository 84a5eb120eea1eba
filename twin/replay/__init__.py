"""Working with recorded sessions: replaying a recording onto the bus (:mod:`.bus_replay`),
counterfactuals, i.e. another service on the recorded inputs (:mod:`.reestimate`) or the run again
with a service swapped (:mod:`.resimulate`), both through :mod:`.swaps`, a recorded run continued
from an instant with a component swapped (:mod:`.fork`, ``twin fork``), and reports with plots
(:mod:`.report`).
"""
