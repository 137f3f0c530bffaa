"""§4.4.2 Fixing the S-joint of a leg (table row "locked S4": rank 29).

One lock set: S-joint 4 is locked, so the platform turns rigidly with leg 4
about A4. Nothing is measured but the leg readings. Z and E are not seen
(eqs. 23-24), and sliding B4 along the locked leg keeps the lock, so one more
platform parameter is lost (§4.4.4). Factor graph, variables in (), factors in []::

                         ( L0 )                      L0: Rot3, leg-4 body orientation relative to F_E
            .--------------+-----------------.
            |              |                 |
      [S4 lock 1]    [S4 lock 2]   ...   [S4 lock n]  3 equations each, on (X_k, G, L0)
            |   \\          |   \\             |   \\
          (X1)   \\       (X2)  \\   ...     (Xn)  \\    X_k: Pose3 of configuration k
            |     '.       |     '.          |     '.
        [legs 1]   |   [legs 2]   |  ... [legs n]   |  ||A_i - T_k B_i|| = q_i + qoff_i
             \\      |       |      |        /       |
              '------------ ( G ) -------------------'  G: 42 geometry parameters

Run: python scenarios/s4_4_2_locked_sjoint.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

if __name__ == "__main__":
    run_section(MethodSpec("locked", locked=("S4",)), __doc__, __file__)
