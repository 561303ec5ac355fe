"""The arm key: what is signed with it verifies, anything changed or signed otherwise does not, and a key file that
others can read, or that is short or not hex, is refused with a line naming it."""
import os

import pytest

from ecs_runtime import auth, ecs_lcm


def a_target():
    msg = ecs_lcm.ee_target_t()
    msg.session_id, msg.seq, msg.quaternion_wxyz = 7, 3, [1.0, 0.0, 0.0, 0.0]
    return msg


def test_a_signed_target_verifies_and_any_change_or_other_key_does_not():
    key, other = bytes(32), bytes(range(32))
    msg = auth.sign(a_target(), key)
    assert auth.verify(msg, key) and not auth.verify(msg, other)
    decoded = ecs_lcm.ee_target_t.decode(msg.encode())
    assert auth.verify(decoded, key)
    decoded.seq = 2**63 - 1
    assert not auth.verify(decoded, key)
    assert not auth.verify(a_target(), key)  # unsigned: mac all zero


def test_a_key_file_is_made_for_its_owner_only_and_read_back(tmp_path):
    path = auth.write_key_file(tmp_path / "arm.key")
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert len(auth.read_key(path)) == auth.KEY_BYTES
    with pytest.raises(FileExistsError):
        auth.write_key_file(path)


@pytest.mark.parametrize("text, mode, message", [
    ("aa" * 32, 0o644, "readable by others"),
    ("abcd", 0o600, "at least 32 needed"),
    ("zz" * 32, 0o600, "not hex"),
])
def test_a_bad_key_file_is_named(tmp_path, text, mode, message):
    path = tmp_path / "arm.key"
    path.write_text(text)
    path.chmod(mode)
    with pytest.raises(auth.AuthError, match=message):
        auth.read_key(path)
    with pytest.raises(auth.AuthError, match="file not found"):
        auth.read_key(tmp_path / "missing.key")
