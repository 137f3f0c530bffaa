"""§4.5 Calibration with sensors on U-joints, both angles of joints 1, 3 and 5 (table row: rank 30).

Each configuration k has its six leg readings and the six absolute angles
theta1, theta2 of U-joints 1, 3 and 5. Still 30 parameters (Z and E are lost,
eqs. 23-24), but much better conditioned than with one angle. Factor graph,
variables in (), factors in []::

      [enc 1]       [enc 2]     ...    [enc n]       theta1, theta2 of U-joints 1, 3, 5: 6 equations
        |  \\          |  \\               |  \\
        |   '----------|---'---------------|---'-----.   (the angles depend on the geometry in G)
       (X1)          (X2)      ...      (Xn)         |   X_k: Pose3 of configuration k
         |             |                  |          |
      [legs 1]      [legs 2]   ...     [legs n]      |   ||A_i - T_k B_i|| = q_i + qoff_i
          \\            |                 /           |
           '-------- ( G ) -------------'------------'   G: 42 geometry parameters

Run: python scenarios/s4_5_encoders_six_angles.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

ANGLES = ((1, 1), (1, 2), (3, 1), (3, 2), (5, 1), (5, 2))

if __name__ == "__main__":
    run_section(MethodSpec("encoders", encoders=ANGLES), __doc__, __file__)
