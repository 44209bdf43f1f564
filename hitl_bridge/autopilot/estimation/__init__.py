"""State estimation from the sensors alone: the shells and the algorithm (:mod:`.estimator`),
its compiled kernels (:mod:`.kernels`), its parameters and packed arrays (:mod:`.layout`)."""
