"""§4.4.3 Mixing the data of locking different joints (table row "locked U1,S4": rank 30, eqs. 23-24).

Two lock sets: U-joint 1 locked in the first half of the configurations,
S-joint 4 in the second. Only Z and E (the 12 frame coordinates of eqs. 23-24)
are lost: 30 parameters, the most a self-calibration can identify (§4.4.4).
Factor graph, variables in (), factors in []::

              ( L0 )                             ( L1 )        L0: leg-1 direction (theta1, theta2)
           .----+------.                      .----+------.    L1: Rot3 of leg 4 relative to F_E
           |           |                      |           |
     [U1 lock 1] ... [U1 lock m]       [S4 lock m+1] ... [S4 lock n]    on (X_k, G, L_s)
           |           |                      |           |
         (X1)   ...  (Xm)                  (Xm+1)   ...  (Xn)          X_k: Pose3
           |           |                      |           |
       [legs 1] ... [legs m]              [legs m+1] ... [legs n]      six leg equations
            \\          \\                      /           /
             '----------'------- ( G ) ------'-----------'             G: 42 parameters
                                   (the lock factors reach G too)

Run: python scenarios/s4_4_3_locked_two_joints.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

if __name__ == "__main__":
    run_section(MethodSpec("locked", locked=("U1", "S4")), __doc__, __file__)
