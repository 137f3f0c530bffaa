"""Plans weigh each candidate by the σ its readings are expected to have there (σ columns of a candidates file)."""
import csv

import numpy as np

from gcal.cli import main
from gcal.model.lie import matrix_to_quaternion
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise
from gcal.planning.candidates import Candidates, sample_candidates
from gcal.planning.information import candidate_information
from gcal.model.robot import TABLE_1

SPEC = MethodSpec("position")
NAMES = [n for n in SPEC.layout().names if n not in ("yB2", "zB2", "zB6")]


def _candidates(n, seed):
    return sample_candidates(TABLE_1, SPEC, n, np.random.default_rng(seed))


def test_sigma_columns_of_every_reading_three_times_the_noise_divide_the_information_by_three():
    c = _candidates(40, 1)
    noise = Noise()
    sigmas = {f"sigma_q{i}": np.full(c.n, 3 * noise.q) for i in range(1, 7)}
    sigmas |= {f"sigma_p{a}": np.full(c.n, 3 * noise.position) for a in "xyz"}
    plain = candidate_information(TABLE_1, SPEC, c, NAMES)
    weighted = candidate_information(TABLE_1, SPEC, Candidates(c.world_R_ee, c.world_t_ee, c.lock, c.lock_set,
                                                               c.source, sigmas), NAMES)
    scale = np.abs(plain.F).max()
    assert np.abs(weighted.F * 3 - plain.F).max() <= 1e-12 * scale      # F is linear in 1/σ: rounding only


def test_a_plan_avoids_candidates_whose_points_are_six_times_less_certain(tmp_path, capsys):
    c = _candidates(200, 2)
    noisy = np.arange(c.n) % 2 == 1
    sigma = np.where(noisy, 6 * Noise().position, Noise().position)
    quat = matrix_to_quaternion(c.world_R_ee)
    with open(tmp_path / "candidates.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["target_px", "target_py", "target_pz", "target_qw", "target_qx", "target_qy", "target_qz",
                    "sigma_px", "sigma_py", "sigma_pz"])
        for k in range(c.n):
            w.writerow([*(repr(float(v)) for v in c.world_t_ee[k]), *(repr(float(v)) for v in quat[k]),
                        *[repr(float(sigma[k]))] * 3])
    assert main(["plan", "--method", "position", "--configs", "30", "--candidates", str(tmp_path / "candidates.csv"),
                 "--out", str(tmp_path / "plan.csv")]) == 0
    with open(tmp_path / "plan.csv") as f:
        chosen = [float(r["target_px"]) for r in csv.DictReader(f)]
    index = {float(v): k for k, v in enumerate(c.world_t_ee[:, 0])}
    picked_noisy = sum(noisy[index[x]] for x in chosen)
    assert picked_noisy <= 3, picked_noisy        # 36× less information each: at most a tenth of the plan
