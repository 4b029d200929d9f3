"""The applications, each one command of ``python -m cosim`` that owns its arguments
(``add_arguments(parser)``) and its work (``command(args)``, the exit status): the thesis
campaign and single runs (:mod:`.campaign`), studies on Dask (:mod:`.study`), calibration
(:mod:`.calibrate`), the valve step tests (:mod:`.verify`), the readings of the thesis
(:mod:`.readings`), agreement with the reference (:mod:`.agreement`), convergence
(:mod:`.convergence`), the valve gain's identification (:mod:`.identify`), the benchmark
(:mod:`.bench`), the design analyses (:mod:`.analysis`) and the build (:mod:`.build`)."""
