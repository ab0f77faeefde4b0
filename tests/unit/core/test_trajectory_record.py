import numpy as np
import pytest

from nrtool.core.trajectory import Trajectory


def _kw(n=4):
    return dict(  # noqa: C408
        t=np.arange(n) * 0.05,
        y=np.zeros((n, 3)),
        y_target=np.zeros((n, 3)),
        v_cmd=np.zeros((n, 3)),
        phi=np.zeros((n, 3)),
        phi_decoded=np.zeros((n, 3)),
        safety_active=np.zeros(n, bool),
        overlap=np.zeros((n, 2), bool),
        q=np.zeros((n, 7)),
        obstacle=np.zeros((n, 3)),
        start=np.zeros(3),
        goal=np.ones(3),
        pair_names=("a|o", "b|o"),
    )


def test_roundtrip_readonly_and_digest():
    tr = Trajectory(**_kw())
    assert len(tr) == 4
    assert not tr.y.flags.writeable
    back = Trajectory.from_arrays(tr.arrays(), pair_names=tr.pair_names)
    assert back.digest() == tr.digest()
    kw = _kw()
    kw["y"] = kw["y"].copy()
    kw["y"][2, 1] = 1e-300
    assert Trajectory(**kw).digest() != tr.digest()


def test_validation():
    kw = _kw()
    kw["y"] = np.zeros((3, 3))
    with pytest.raises(ValueError, match=r"Trajectory\.y"):
        Trajectory(**kw)
    kw = _kw()
    kw["t"] = np.array([0.0, 0.1, 0.1, 0.2])
    with pytest.raises(ValueError, match="strictly increasing"):
        Trajectory(**kw)
    kw = _kw()
    kw["pair_names"] = ("a|o",)
    with pytest.raises(ValueError, match="pair_names"):
        Trajectory(**kw)
