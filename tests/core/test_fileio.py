"""core.fileio: atomic outputs with the permissions a plain open / mkdir gives (the
user's umask), not tempfile's owner-only ones; an overwritten file keeps its own; a failed
write leaves the old file and no temporary behind."""
import os
import stat
import sys

import pytest

from markerless_mocap.core import fileio

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX permission bits")


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def _mode(p):
    return stat.S_IMODE(os.stat(p).st_mode)


def test_new_files_and_folders_follow_the_umask(tmp_path, umask_022):
    p = tmp_path / "out" / "take.bvh"
    fileio.atomic_write_text(p, "HIERARCHY\n")
    assert p.read_text() == "HIERARCHY\n" and _mode(p) == 0o644
    fileio.atomic_write_bytes(tmp_path / "a.bin", b"\x00\x01")
    assert _mode(tmp_path / "a.bin") == 0o644
    d = fileio.make_temp_dir(str(tmp_path / "takes"), ".track-")
    assert os.path.basename(d).startswith(".track-") and _mode(d) == 0o755
    assert fileio.make_temp_dir(str(tmp_path / "takes"), ".track-") != d
    os.umask(0o027)
    fileio.atomic_write_text(tmp_path / "b.txt", "x")
    assert _mode(tmp_path / "b.txt") == 0o640


def test_an_overwritten_file_keeps_its_mode_and_a_failed_write_keeps_the_file(tmp_path, umask_022):
    p = tmp_path / "report.json"
    p.write_text("{}")
    os.chmod(p, 0o600)
    fileio.atomic_write_text(p, '{"frames": 3}')
    assert p.read_text() == '{"frames": 3}' and _mode(p) == 0o600
    with pytest.raises(RuntimeError):
        with fileio.atomic_path(p) as tmp:
            open(tmp, "w").write("half")
            raise RuntimeError("writer failed")
    assert p.read_text() == '{"frames": 3}'
    assert sorted(os.listdir(tmp_path)) == ["report.json"]
