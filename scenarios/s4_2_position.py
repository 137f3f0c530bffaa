"""§4.2 Calibration with measurement of the platform position (table row "position": rank 39, eq. 13).

Each configuration k has its six leg readings and the measured position of the
origin of F_E (a laser tracker); the pose is an unknown fixed by the legs (the
paper's DKM). E's orientation about the measured point cannot be found:
yB2, zB2, zB6 are held (eq. 13). Factor graph, variables in (), factors in []::

      [pos 1]       [pos 2]     ...    [pos n]       t_k - p_k = 0: 3 equations
         |             |                  |
       (X1)          (X2)      ...      (Xn)         X_k: Pose3 of configuration k
         |             |                  |
      [legs 1]      [legs 2]   ...     [legs n]      ||A_i - T_k B_i|| = q_i + qoff_i, i = 1..6
          \\            |                 /
           '-------- ( G ) -------------'            G: xA1 ... zB6, qoff1 ... qoff6 (42)

Run: python scenarios/s4_2_position.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

if __name__ == "__main__":
    run_section(MethodSpec("position"), __doc__, __file__)
