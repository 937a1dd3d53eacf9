"""Every file of the C3D zoo either reads or fails with one clear line, in bounded memory."""

import json
import subprocess
import sys

import pytest

from mocap_core.io.c3d import C3DError, read_take
from tests.conftest import SHARED

ZOO = SHARED / "c3d_zoo"
needs_zoo = pytest.mark.skipif(not ZOO.is_dir(), reason="../shared/data/c3d_zoo is not present")

EXPECTED_FAILURES = {
    "btk_Eb015si_mips_int.c3d": "unsupported processor format",
    "btk_empty.c3d": "file is empty",
    "btk_badParameterOffset.c3d": "corrupt parameter section",
    "c3dio_simple_1k.c3d": "unknown processor type",
    "c3dio_truncated.c3d": "truncated or corrupt",
    # A description length byte of 163 (ezc3d reads it signed and asks for ~2**64 bytes: bad_alloc).
    "c3dorg_BKINtechnologies.c3d": "corrupt parameter section",
    "c3dorg_bad_parameter_section.c3d": "corrupt parameter section",
    # Also has OFFSET as floats (ezc3d: "OFFSET parameter is not an INT"); the pre-check sees this first.
    "c3dorg_Dance_offset_not_int.c3d": "POINT:FRAMES is 500, the header declares 499 frames",
    "c3dorg_phasespace_no_frames.c3d": "has no points",
    "nimble_no_points.c3d": "has no points",
}


@needs_zoo
@pytest.mark.parametrize("path", sorted(ZOO.glob("*.c3d")), ids=lambda p: p.name)
def test_zoo_file_reads_or_fails_clearly(path):
    if path.name in EXPECTED_FAILURES:
        with pytest.raises(C3DError) as info:
            read_take(path)
        message = str(info.value)
        assert message.startswith(str(path)) and EXPECTED_FAILURES[path.name] in message
        assert "\n" not in message
    else:
        take = read_take(path)
        assert take.n_frames > 0 and take.n_markers > 0


@pytest.mark.slow
@needs_zoo
def test_reading_the_whole_zoo_stays_under_a_gigabyte():
    script = (
        "import json, resource, sys, pathlib\n"
        "from mocap_core.io.c3d import read_take, C3DError\n"
        "for p in sorted(pathlib.Path(sys.argv[1]).glob('*.c3d')):\n"
        "    try: read_take(p)\n"
        "    except C3DError: pass\n"
        # VmHWM is this process's own peak; ru_maxrss can carry the parent's peak over exec.
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')]\n"
        "peak = int(hwm[0].split()[1]) if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
        "print(json.dumps(peak / 1024))\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(ZOO)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) < 1024  # MB peak RSS, where a naive reader asks for more than 10 GB


@needs_zoo
@pytest.mark.parametrize(
    "path", [p for p in sorted(ZOO.glob("*.c3d")) if p.name not in EXPECTED_FAILURES], ids=lambda p: p.name
)
def test_zoo_file_survives_fill_and_write(path, tmp_path):
    import numpy as np

    from mocap_core import SplineInterpolationFiller, write_filled_c3d

    take = read_take(path)
    result = SplineInterpolationFiller().fit().fill(take)
    write_filled_c3d(path, result.take, tmp_path / path.name)
    back = read_take(tmp_path / path.name, take.marker_set)
    np.testing.assert_allclose(back.positions, result.take.positions, atol=0.05, equal_nan=True)


@pytest.mark.slow
@needs_zoo
def test_info_over_the_zoo_prints_no_traceback(capsys):
    from mocap_fill.cli import main

    assert main(["info", str(ZOO)]) == 1  # some files are broken on purpose
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and "Traceback" not in captured.out
    errors = [line for line in captured.err.splitlines() if line.strip()]
    assert len(errors) == len(EXPECTED_FAILURES)
    assert all(line.startswith("mocap-fill: ") and str(ZOO) in line for line in errors)
    assert captured.out.count("frames: ") == len(list(ZOO.glob("*.c3d"))) - len(EXPECTED_FAILURES)
