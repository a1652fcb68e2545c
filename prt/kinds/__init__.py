"""Transfer kinds: one registered entry per representation of transfer
(:mod:`prt.kinds.registry`; the interface is :mod:`prt.kinds.base`). Built in:
``scalar`` and ``channel`` vector transfer (:mod:`prt.kinds.vector`), ``glossy`` and
``glossy_channel`` transfer matrices (:mod:`prt.kinds.glossy`), and the compressed
(CPCA) form of each, ``cpca_<kind>`` (:mod:`prt.kinds.cpca`).
"""

from prt.kinds import cpca, glossy, vector  # noqa: F401  (registers the built-in kinds)
