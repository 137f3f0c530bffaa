"""Lock sets of a campaign (docs/files.md, columns ``lock`` and ``lock_set``): the labels naming a joint
(``U3``, ``S4``), the sets of rows each lock ties, and their checks."""
import re

import numpy as np

from gcal.errors import GcalInputError
from gcal.model.parameters import N_LEGS


def parse_lock_label(label: str, n_legs: int = N_LEGS) -> tuple[str, int]:
    """``"U3"`` → ``("U", 3)``. Raises :class:`GcalInputError` for a label naming no joint of ``n_legs`` legs."""
    text = label.strip()
    if re.fullmatch(r"[USus][0-9]{1,3}", text) and 1 <= int(text[1:]) <= n_legs:
        return text[0].upper(), int(text[1:])
    shown = label if len(label) <= 40 else label[:37] + "..."
    raise GcalInputError(f"lock label {shown!r} names no joint; expected U1…U{n_legs} or S1…S{n_legs}")


def lock_sets_of(lock, lock_set, n_legs: int) -> dict[int, tuple[str, int, np.ndarray]]:
    """``{set id: (joint kind "U"/"S", leg 1-based, row indices)}`` of the labels ``lock`` and ids ``lock_set``."""
    sets = {}
    for s in np.unique(lock_set[lock_set >= 0]):
        rows = np.flatnonzero(lock_set == s)
        kind, leg = parse_lock_label(lock[rows[0]], n_legs)
        sets[int(s)] = (kind, leg, rows)
    return sets


def _names_a_joint(label: str, n_legs: int) -> bool:
    try:
        parse_lock_label(label, n_legs)
    except GcalInputError:
        return False
    return True


def validate_locks(campaign, where: str) -> None:
    """Lock columns given together, labels naming joints, one joint and at least two rows per set
    (``campaign``: a :class:`gcal.io.campaign.Campaign`)."""
    labels = np.asarray(campaign.lock, dtype=object)
    apart = np.flatnonzero((labels == "") != (campaign.lock_set < 0))
    wrong = [label for label in set(campaign.lock) - {""} if not _names_a_joint(label, campaign.n_legs)]
    named = np.flatnonzero(np.isin(labels, wrong)) if wrong else np.empty(0, dtype=int)
    if apart.size and (not named.size or apart[0] <= named[0]):
        raise GcalInputError(f"{where} row {apart[0] + 1}: 'lock' and 'lock_set' must be given together")
    if named.size:
        parse_lock_label(campaign.lock[named[0]], campaign.n_legs)
    for s in np.unique(campaign.lock_set[campaign.lock_set >= 0]):
        rows = np.flatnonzero(campaign.lock_set == s)
        labels = {campaign.lock[r].upper() for r in rows}
        if len(labels) > 1:
            raise GcalInputError(f"{where}: lock set {s} mixes joints {', '.join(sorted(labels))}")
        if len(rows) < 2:
            raise GcalInputError(f"{where}: lock set {s} ({campaign.lock[rows[0]]}) has one row; "
                                 "a lock set needs at least two configurations")
