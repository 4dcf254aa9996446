"""Image stage: acoustic reverse-time migration of shots.nc with Devito.

Modules: :mod:`~pipeline.image.operators` (Devito equations), :mod:`~pipeline.image.solver`
(:class:`~pipeline.image.solver.Migrator`, cached Operators), :mod:`~pipeline.image.driver`
(migration model, data conditioning, ``main(argv)``), :mod:`~pipeline.image.ensemble`
(statistics and fault metrics of the images of an ensemble; its report panels are
:mod:`pipeline.report.images`).
"""
