"""The vocabulary every layer above shares, with no backend in it: the robot protocol
and its snapshot (:mod:`.model`), desired motions (:mod:`.trajectories`), the problem
(:mod:`.problem`), a step and its status (:mod:`.step`), a run's result
(:mod:`.result`), its metrics (:mod:`.metrics`) and the bounded-and-at-rest goal
(:mod:`.stability`)."""
