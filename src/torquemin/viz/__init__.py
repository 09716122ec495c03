"""Views of runs: matplotlib figures (:mod:`.plotting`), videos of the planar arm
(:mod:`.animation`) and text tables (:mod:`.table`). Not loaded by ``import torquemin``
(matplotlib is imported on first use of these modules)."""
