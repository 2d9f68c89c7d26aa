"""How the global planner imposes a pointwise constraint (clearance, conditioning, torque).

Shared by :mod:`.solve` (conditioning, torque) and :mod:`.clearance`, so neither imports the
other for them.
"""

from __future__ import annotations

__all__ = ["ACTIVATE", "CAP"]

#: a pointwise constraint (clearance, conditioning, torque) is clipped at this value: farther
#: from its bound it is constant (zero gradient) and costs no derivative
CAP = 1.0
#: a pair, a conditioning point or a torque point is imposed when the fine check finds the
#: path within this fraction of its bound (clearance: within margin (1 + this))
ACTIVATE = 1.0
