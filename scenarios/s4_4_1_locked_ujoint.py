"""§4.4.1 Fixing the U-joint of a leg (table row "locked U1": rank 29).

One lock set: U-joint 1 is locked, so leg 1 keeps its direction in F_0 while
its length and the platform orientation vary. Nothing is measured but the leg
readings. Z and E are not seen (eqs. 23-24), and sliding A1 along the locked
leg keeps the lock, so one more base parameter is lost (§4.4.4). Factor graph,
variables in (), factors in []::

                         ( L0 )                      L0: direction (theta1, theta2) of leg 1 in F_0
            .--------------+-----------------.
            |              |                 |
      [U1 lock 1]    [U1 lock 2]   ...   [U1 lock n]  2 equations each, on (X_k, G, L0)
            |   \\          |   \\             |   \\
          (X1)   \\       (X2)  \\   ...     (Xn)  \\    X_k: Pose3 of configuration k
            |     '.       |     '.          |     '.
        [legs 1]   |   [legs 2]   |  ... [legs n]   |  ||A_i - T_k B_i|| = q_i + qoff_i
             \\      |       |      |        /       |
              '------------ ( G ) -------------------'  G: 42 geometry parameters

Run: python scenarios/s4_4_1_locked_ujoint.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

if __name__ == "__main__":
    run_section(MethodSpec("locked", locked=("U1",)), __doc__, __file__)
