"""Campaign CSV files (docs/files.md): round trip, parsing, and one clear error per bad file."""
from dataclasses import replace

import numpy as np
import pytest

from gcal.io.campaign import Campaign, read_campaign, write_campaign
from gcal.errors import GcalInputError


def mixed_campaign():
    """Eight rows: positions, a full pose, inclinometers, two lock sets, a few encoders, a config id."""
    rng = np.random.default_rng(0)
    n = 8
    campaign = Campaign.empty(0.18 + rng.normal(scale=0.01, size=(n, 6)))
    position, orientation = campaign.position.copy(), campaign.orientation.copy()
    alpha, encoders = campaign.alpha.copy(), campaign.encoders.copy()
    position[:3] = rng.normal(size=(3, 3))                 # rows 0-1 position only, row 2 full pose
    quaternion = rng.normal(size=4)
    orientation[2] = quaternion / np.linalg.norm(quaternion)
    alpha[[3, 7]] = rng.normal(scale=0.1, size=(2, 2))
    encoders[1, 1, 0] = 0.1                                # theta1_2
    encoders[4, 4, 1] = -0.2                               # theta2_5
    encoders[7, 4, 1] = 0.3
    return replace(campaign, position=position, orientation=orientation, alpha=alpha, encoders=encoders,
                   lock=("", "", "", "", "U3", "U3", "S5", "S5"), lock_set=[-1, -1, -1, -1, 0, 0, 1, 1],
                   extra={"config": [f"c{k}, shift 2" for k in range(n)]})


def test_round_trip_of_mixed_rows(tmp_path):
    campaign = mixed_campaign()
    path = tmp_path / "campaign.csv"
    write_campaign(campaign, path)
    back = read_campaign(path)
    for attr in ("q", "position", "orientation", "alpha", "encoders", "lock_set"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(campaign, attr), err_msg=attr)
    assert back.lock == campaign.lock
    assert back.extra == campaign.extra
    assert list(back.has_position) == [True, True, True, False, False, False, False, False]
    assert list(back.has_pose) == [False, False, True, False, False, False, False, False]
    assert {s: (kind, leg, list(rows)) for s, (kind, leg, rows) in back.lock_sets().items()} == \
        {0: ("U", 3, [4, 5]), 1: ("S", 5, [6, 7])}


def test_columns_land_where_their_names_say(tmp_path):
    path = tmp_path / "campaign.csv"
    path.write_text("config,q1,q2,q3,q4,q5,q6,px,py,pz,alpha1,alpha2,theta2_5,lock,lock_set\n"
                    "a,0.1,0.2,0.3,0.4,0.5,0.6,1.5,2.5,3.5,,,0.7,u2,4\n"
                    "b,1.1,1.2,1.3,1.4,1.5,1.6,,,,0.01,0.02,,U2,4\n")
    c = read_campaign(path)
    np.testing.assert_array_equal(c.q, [[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [1.1, 1.2, 1.3, 1.4, 1.5, 1.6]])
    np.testing.assert_array_equal(c.position, [[1.5, 2.5, 3.5], [np.nan] * 3])
    np.testing.assert_array_equal(c.alpha, [[np.nan] * 2, [0.01, 0.02]])
    encoders = np.full((2, 6, 2), np.nan)
    encoders[0, 4, 1] = 0.7                                # theta2_5: angle 2 of U-joint 5
    np.testing.assert_array_equal(c.encoders, encoders)
    np.testing.assert_array_equal(c.orientation, np.full((2, 4), np.nan))
    assert c.lock_sets()[4][:2] == ("U", 2)
    assert c.extra == {"config": ["a", "b"]}


Q = "q1,q2,q3,q4,q5,q6"
ROW = "0.1,0.2,0.3,0.4,0.5,0.6"

BAD_FILES = {
    "missing-q": ("q1,q2,q3,q4,q5\n0.1,0.2,0.3,0.4,0.5\n", "missing column 'q6'"),
    "empty-q": (f"{Q}\n0.1,0.2,,0.4,0.5,0.6\n", "row 1: empty 'q3'"),
    "nan": (f"{Q},px,py,pz\n{ROW},1,nan,3\n", "row 1: 'py' is 'nan'"),
    "not-a-number": (f"{Q}\n{ROW}\n0.1,0.2,0.3,four,0.5,0.6\n", "row 2: 'q4' is not a number: 'four'"),
    "lock-U7": (f"{Q},lock,lock_set\n{ROW},U7,0\n{ROW},U7,0\n", "row 1: lock label 'U7' names no joint"),
    "lock-X1": (f"{Q},lock,lock_set\n{ROW},X1,0\n{ROW},X1,0\n", "row 1: lock label 'X1' names no joint"),
    "lock-set-of-one": (f"{Q},lock,lock_set\n{ROW},U3,0\n{ROW},,\n", "lock set 0 (U3) has one row"),
    "lock-set-mixes-joints": (f"{Q},lock,lock_set\n{ROW},U3,0\n{ROW},S3,0\n", "lock set 0 mixes joints S3, U3"),
    "lock-without-set": (f"{Q},lock,lock_set\n{ROW},U3,\n{ROW},U3,0\n{ROW},U3,0\n",
                         "row 1: 'lock' and 'lock_set' must be given together"),
    "partial-position": (f"{Q},px,py,pz\n{ROW},1,2,3\n{ROW},1,,3\n", "row 2: px, py, pz must be given together"),
    "typo-p_z": (f"{Q},px,py,p_z\n{ROW},1,2,3\n", "no column 'pz', which goes with 'px', 'py'; column 'p_z' is not "
                 "a column gcal knows: is it 'pz'?"),
    "pz-missing": (f"config,{Q},px,py,note\n1,{ROW},1,2,x\n", "no column 'pz', which goes with 'px', 'py'; "
                   "columns gcal does not know: 'config', 'note'"),
    "lock-set-column-missing": (f"{Q},lock,lockset\n{ROW},U3,0\n", "no column 'lock_set', which goes with 'lock'; "
                                "column 'lockset' is not a column gcal knows: is it 'lock_set'?"),
    "non-unit-quaternion": (f"{Q},px,py,pz,qw,qx,qy,qz\n{ROW},1,2,3,1,0.1,0,0\n", "row 1: quaternion qw, qx, qy, qz is not unit"),
    "orientation-without-position": (f"{Q},qw,qx,qy,qz\n{ROW},1,0,0,0\n", "row 1: an orientation needs px, py, pz"),
    "short-row": (f"{Q}\n0.1,0.2,0.3,0.4,0.5\n", "row 1: 5 cells, header has 6"),
    "header-only": (f"{Q}\n", "no configurations"),
    "empty": ("", "empty file"),
}


@pytest.mark.parametrize("text, expected", BAD_FILES.values(), ids=BAD_FILES.keys())
def test_bad_file_gives_one_clear_error(tmp_path, text, expected):
    path = tmp_path / "campaign.csv"
    path.write_text(text)
    with pytest.raises(GcalInputError) as caught:
        read_campaign(path)
    message = str(caught.value)
    assert message.startswith(f"campaign file {path}") and "\n" not in message
    assert expected in message


def test_missing_file(tmp_path):
    with pytest.raises(GcalInputError, match="no such file"):
        read_campaign(tmp_path / "absent.csv")
