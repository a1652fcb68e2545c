"""Transfer kinds: one registered entry per representation of transfer
(:mod:`prt.kinds.registry`; the interface is :mod:`prt.kinds.base`). Built in:
``scalar`` and ``channel`` vector transfer (:mod:`prt.kinds.vector`), ``glossy`` and
``glossy_channel`` transfer matrices (:mod:`prt.kinds.glossy`).
"""

from prt.kinds import glossy, vector  # noqa: F401  (registers the built-in kinds)
