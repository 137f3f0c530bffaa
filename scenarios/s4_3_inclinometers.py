"""§4.3 Calibration using two inclinometers (table row "inclinometers": rank 36, eqs. 16-17 a gauge).

Each configuration k has its six leg readings and two inclinometer angles
alpha_j = asin(z_-1 . R_k u_j), the axes u1, u2 at the angle gamma (a parameter).
The base position and heading and E's origin are not seen: 4 base and 3
platform parameters are held. Factor graph, variables in (), factors in []::

      [incl 1]      [incl 2]    ...    [incl n]      alpha1, alpha2: 2 equations
        |  \\          |  \\               |  \\
        |   '----------|---'---------------|---'-----.   (the angles depend on gamma, in G)
       (X1)          (X2)      ...      (Xn)         |   X_k: Pose3 of configuration k
         |             |                  |          |
      [legs 1]      [legs 2]   ...     [legs n]      |   ||A_i - T_k B_i|| = q_i + qoff_i
          \\            |                 /           |
           '-------- ( G ) -------------'------------'   G: 42 geometry parameters + gamma

Run: python scenarios/s4_3_inclinometers.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

if __name__ == "__main__":
    run_section(MethodSpec("inclinometers"), __doc__, __file__)
