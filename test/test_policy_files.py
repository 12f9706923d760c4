"""Policy file round trip and every refusal case."""
import io
import json
import shutil
import zipfile

import numpy as np
import pytest

from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import (FORMAT_VERSION, PolicyFileError, PolicyLibrary, PolicyTable,
                                         load_policy, write_index)


def make_policy(v=1.0):
    axis = np.linspace(0, 3, 7)
    return PolicyTable("planar", v, ("pitch_rate",), (axis,), ("step_angle", "ankle_torque"),
                       {"step_angle": 0.5 + 0.01 * axis, "ankle_torque": 0.1 * axis},
                       value=axis ** 2,
                       metadata={"equilibrium": {"forward_speed": v, "top_pitch_rate": v / 2}})


def rewrite_npz(src, dst, mutate):
    """Copy an npz, letting ``mutate(name, array) -> array`` change members (hash untouched)."""
    with np.load(src, allow_pickle=False) as z:
        arrays = {n: z[n] for n in z.files}
    arrays = {n: mutate(n, a) for n, a in arrays.items()}
    with open(dst, "wb") as f:
        np.savez(f, **arrays)


def test_round_trip(tmp_path):
    pol = make_policy()
    sha = pol.save(tmp_path / "p.npz")
    back = load_policy(tmp_path / "p.npz", expected_sha256=sha)
    assert back.v == 1.0 and back.state_names == ("pitch_rate",)
    for k in pol.actions:
        np.testing.assert_array_equal(back.actions[k], pol.actions[k])
    np.testing.assert_array_equal(back.value, pol.value)
    assert back.metadata["format_version"] == FORMAT_VERSION
    assert back.action(1.25) == pytest.approx((0.5125, 0.125))


def test_lookup_interpolates_and_clamps():
    pol = make_policy()
    assert pol.action(-1.0) == pol.action(0.0)
    assert pol.action(99.0) == pol.action(3.0)
    assert pol.action(0.25)[1] == pytest.approx(0.025)


def test_truncated_file_is_refused(tmp_path):
    p = tmp_path / "p.npz"
    make_policy().save(p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match=r"p\.npz: truncated or corrupt"):
        load_policy(p)


def test_bit_flipped_file_is_refused(tmp_path):
    p = tmp_path / "p.npz"
    make_policy().save(p)
    data = bytearray(p.read_bytes())
    data[len(data) // 3] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(PolicyFileError, match=r"p\.npz"):
        load_policy(p)


def test_tampered_table_is_refused(tmp_path):
    p = tmp_path / "p.npz"
    make_policy().save(p)
    q = tmp_path / "q.npz"
    rewrite_npz(p, q, lambda n, a: a * 1.01 if n == "action_ankle_torque" else a)
    with pytest.raises(PolicyFileError, match="content SHA-256 mismatch"):
        load_policy(q)


def test_wrong_format_version_is_refused(tmp_path):
    p = tmp_path / "p.npz"
    make_policy().save(p)
    q = tmp_path / "q.npz"

    def bump(n, a):
        if n != "metadata":
            return a
        meta = json.loads(str(a))
        meta["format_version"] = 99
        return np.array(json.dumps(meta))

    rewrite_npz(p, q, bump)
    with pytest.raises(PolicyFileError, match="format version 99 is not supported"):
        load_policy(q)


def test_pickle_payload_is_refused_and_never_unpickled(tmp_path):
    marker = tmp_path / "pwned"

    class Boom:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    q = tmp_path / "evil.npz"
    buf = io.BytesIO()
    np.save(buf, np.array([Boom()], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(q, "w") as z:
        z.writestr("metadata.npy", buf.getvalue())
        z.writestr("value.npy", buf.getvalue())
    with pytest.raises(PolicyFileError, match="refused"):
        load_policy(q)
    assert not marker.exists()


def test_missing_file_and_non_policy_file(tmp_path):
    with pytest.raises(PolicyFileError, match="no such file"):
        load_policy(tmp_path / "absent.npz")
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(PolicyFileError, match="not a policy file"):
        load_policy(other)


def test_library_checks_the_index_sha(tmp_path):
    pols = [make_policy(v) for v in (1.0, 2.0)]
    saved = [(p, p.save(tmp_path / f"v{p.v:05.2f}.npz")) for p in pols]
    write_index(tmp_path, saved)
    lib = PolicyLibrary.load(tmp_path)
    assert [p.v for p in lib.policies] == [1.0, 2.0]
    assert lib.select(1.8)[1].v == 2.0
    # a valid policy file swapped in for another one is caught by the index
    shutil.copy(tmp_path / "v01.00.npz", tmp_path / "v02.00.npz")
    with pytest.raises(PolicyFileError, match="does not match the index"):
        PolicyLibrary.load(tmp_path)


def test_library_without_index_says_what_to_do(tmp_path):
    with pytest.raises(PolicyFileError, match="walker_dp solve"):
        PolicyLibrary.load(tmp_path)


def test_library_refuses_path_escapes_in_the_index(tmp_path):
    (tmp_path / "index.json").write_text(json.dumps(
        {"format_version": FORMAT_VERSION, "policies": [{"file": "../x.npz", "sha256": "0"}]}))
    with pytest.raises(PolicyFileError, match="bad file name"):
        PolicyLibrary.load(tmp_path)


def test_shipped_policies_load_and_are_verified():
    lib = PolicyLibrary.load(default_policy_dir("planar"))
    assert len(lib.policies) == 15
    meta = lib.policies[0].metadata
    for key in ("params", "weights", "discount", "grid", "equilibrium", "content_sha256"):
        assert key in meta
    assert meta["discount"] == 0.99 and meta["grid"]["n_states"] >= 301
