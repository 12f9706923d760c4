"""Where the shipped policy tables are found."""
from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "dp_walker"
_SOURCE_ROOT = Path(__file__).resolve().parent.parent


def policy_root() -> Path:
    """The shipped ``policies/`` folder.

    Order: ``$DP_WALKER_POLICIES``; the source tree (editable or colcon
    ``--symlink-install``); the package share directory of an installed
    package (ament index, then ``sys.prefix/share``).
    """
    env = os.environ.get("DP_WALKER_POLICIES")
    if env:
        return Path(env)
    src = _SOURCE_ROOT / "policies"
    if (src / "planar").is_dir():
        return src
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory(PACKAGE)) / "policies"
        if share.is_dir():
            return share
    except Exception:  # no ament index (plain pip install) or package not indexed
        pass
    return Path(sys.prefix) / "share" / PACKAGE / "policies"


def default_policy_dir(model: str) -> Path:
    """Shipped policy directory of one walker: its registry ``policy_dir`` (``torso_vertical``, ...).

    Names outside the registry (the standing law's ``planar_stand``) map to
    the folder of the same name, ``-`` written ``_``.
    """
    from walker_sim import walkers
    folder = walkers.WALKERS[model].policy_dir if model in walkers.WALKERS else model.replace("-", "_")
    return policy_root() / folder
