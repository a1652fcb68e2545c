"""The precompute: per-vertex SH transfer of a scene mesh.

:mod:`prt.transfer.compute` is the orchestrator (``compute``); its parts, each replaceable
and each a plain function or object of arrays: :mod:`prt.transfer.plan` (geometry and
chunks), :mod:`prt.transfer.sampler` (rays and projection per vertex),
:mod:`prt.transfer.estimators` (one picklable chunk estimator per mode),
:mod:`prt.transfer.store` (finished chunks on disk), :mod:`prt.transfer.executor`
(threads) and :mod:`prt.transfer.bounce` (the interreflection solver).
"""
