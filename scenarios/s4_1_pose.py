"""§4.1 Calibration using the IKM: the full platform pose is measured (table row "pose": rank 42, none lost).

Each configuration k has its six leg readings and a measured pose ^-1T_E; the
leg equations of eq. 1 are the measurements and W is the paper's analytic
eq. 8. Factor graph, variables in (), factors in []::

      [pose 1]      [pose 2]    ...    [pose n]      measured ^-1T_E: 6 equations
         |             |                  |
       (X1)          (X2)      ...      (Xn)         X_k: Pose3 of configuration k
         |             |                  |
      [legs 1]      [legs 2]   ...     [legs n]      ||A_i - T_k B_i|| = q_i + qoff_i, i = 1..6
          \\            |                 /
           '-------- ( G ) -------------'            G: xA1 ... zB6, qoff1 ... qoff6 (42)

Run: python scenarios/s4_1_pose.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

if __name__ == "__main__":
    run_section(MethodSpec("pose"), __doc__, __file__)
