"""§4.5 Calibration with a sensor on a U-joint, one angle (table row "encoders 1.1": rank 30).

Each configuration k has its six leg readings and the absolute angle theta1 of
U-joint 1. One angle is enough for the 30 parameters a self-calibration can
identify; only Z and E (eqs. 23-24) are lost. Factor graph, variables in (),
factors in []::

      [enc 1]       [enc 2]     ...    [enc n]       theta1 of U-joint 1: 1 equation
        |  \\          |  \\               |  \\
        |   '----------|---'---------------|---'-----.   (the angle depends on A1, B1, A2, A6: in G)
       (X1)          (X2)      ...      (Xn)         |   X_k: Pose3 of configuration k
         |             |                  |          |
      [legs 1]      [legs 2]   ...     [legs n]      |   ||A_i - T_k B_i|| = q_i + qoff_i
          \\            |                 /           |
           '-------- ( G ) -------------'------------'   G: 42 geometry parameters

Run: python scenarios/s4_5_encoders_one_angle.py [--robot FILE] [--out DIR] [--seed N]
"""
from _common import run_section

from gcal.io.methods import MethodSpec

if __name__ == "__main__":
    run_section(MethodSpec("encoders", encoders=((1, 1),)), __doc__, __file__)
