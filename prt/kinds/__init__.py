"""Transfer kinds: one registered entry per representation of transfer
(:mod:`prt.kinds.registry`; the interface is :mod:`prt.kinds.base`). Built in:
``scalar`` and ``channel`` vector transfer (:mod:`prt.kinds.vector`).
"""

from prt.kinds import vector  # noqa: F401  (registers the built-in kinds)
