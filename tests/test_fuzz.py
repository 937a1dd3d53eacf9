"""Fuzzing the reader and writer with mutants of real files (fixed seed): every mutant either
fills, with the samples observed in both it and its source unchanged and written back bit for bit,
or fails with one line naming the file. Never a traceback, a crash of the batch or garbage.

Mutants: byte flips (header, parameter section, data), truncations, zeroed blocks, extreme
header fields (integer files too) and changed parameter dimensions. Reads and writes go through
the isolated child (as the CLI and the bulk flow do), so a mutant that crashes ezc3d costs one
file and shows up as a one-line failure.
"""

from __future__ import annotations

import functools
import random
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from mocap_core.fillers.interpolation import LinearInterpolationFiller
from mocap_core.io.c3d import C3DError, read_take
from mocap_core.io.c3d_precheck import BLOCK, read_layout
from mocap_core.io.isolated import read_take_isolated, write_filled_c3d_isolated
from tests.conftest import SAMPLES, SHARED

SEED = 31
SOURCES = [
    SHARED / "cmu41" / "cmu_dribble_shoot_basketball.c3d",  # DEC, integer data
    SHARED / "c3d_zoo" / "btk_Eb015pi_pc_int.c3d",  # Intel, integer data, analogs
    SHARED / "c3d_zoo" / "btk_Eb015vr_dec_real.c3d",  # DEC, float data, analogs
    SHARED / "gait_pig" / "HC21A06.c3d",  # Intel, float data, analogs, model outputs
    SAMPLES / "85_02.c3d",  # Intel, float data (bundled: always present)
]
# Header words a corrupt file may change (byte offset of a 16-bit word): points, analog samples
# per frame, first and last frame, data start block, analog samples per channel.
HEADER_WORDS = (2, 4, 6, 8, 16, 18)
EXTREME_WORDS = (0, 1, 2, 0x7FFF, 0xFFFF)
EXTREME_FLOATS = (0.0, -0.0, 1e-30, -1e30, 1e30, float("nan"), float("inf"), -1.0, 1.0, 0.1)
TIMEOUT_S = 60.0


@dataclass(frozen=True)
class Mutant:
    source: Path
    kind: str
    edit: str
    data: bytes


def _parameter_offsets(source: Path) -> list[tuple[int, int]]:
    """(offset of the dimension count, number of dimensions) of every parameter of ``source``."""
    layout = read_layout(source)
    section = (layout.parameter_block - 1) * BLOCK
    return [(section + p.at - len(p.dims) - 1, len(p.dims)) for p in layout.parameters.values() if p.dims]


def mutants(n: int, seed: int = SEED, sources: list[Path] | None = None) -> list[Mutant]:
    """``n`` mutants of the available sources, the same ones for the same seed."""
    rng = random.Random(seed)
    present = [p for p in (sources or SOURCES) if p.is_file()]
    originals = {p: p.read_bytes() for p in present}
    layouts = {p: read_layout(p) for p in present}
    dims = {p: _parameter_offsets(p) for p in present}
    kinds = ("flip-header", "flip-parameters", "flip-data", "truncate", "zero-block", "header-word", "header-float")
    kinds += ("parameter-dims",)
    out: list[Mutant] = []
    for i in range(n):
        source = present[i % len(present)]
        kind = kinds[(i // len(present)) % len(kinds)] if i < len(present) * len(kinds) else rng.choice(kinds)
        data = bytearray(originals[source])
        layout = layouts[source]
        data_at = (layout.data_start - 1) * BLOCK
        if kind.startswith("flip"):
            low, high = {"flip-header": (0, BLOCK), "flip-parameters": (BLOCK, data_at)}.get(kind, (data_at, len(data)))
            at = rng.randrange(low, high)
            new = rng.randrange(1, 256) ^ data[at]
            edit = f"byte {at} {data[at]:02X}->{new:02X}"
            data[at] = new
        elif kind == "truncate":
            keep = rng.randrange(0, len(data))
            edit = f"cut to {keep} bytes"
            del data[keep:]
        elif kind == "zero-block":
            at = rng.randrange(0, len(data) // BLOCK) * BLOCK
            edit = f"zeroed 512 bytes at {at}"
            data[at : at + BLOCK] = bytes(len(data[at : at + BLOCK]))
        elif kind == "header-word":
            at = rng.choice(HEADER_WORDS)
            old = struct.unpack_from("<H", data, at)[0]
            value = rng.choice((*EXTREME_WORDS, old + 1, max(old - 1, 0)))
            edit = f"header word at {at}: {old} -> {value}"
            struct.pack_into("<H", data, at, value & 0xFFFF)
        elif kind == "header-float":
            at = rng.choice((12, 20))  # scale factor, frame rate (Intel float layout, also on DEC files)
            value = rng.choice(EXTREME_FLOATS)
            edit = f"header float at {at} -> {value}"
            struct.pack_into("<f", data, at, value)
        else:
            at, count = rng.choice(dims[source])
            dim = at + 1 + rng.randrange(count)
            value = rng.choice((0, 1, 255, max(data[dim] - 1, 0), min(data[dim] + 1, 255)))
            edit = f"parameter dimension byte {dim}: {data[dim]} -> {value}"
            data[dim] = value
        out.append(Mutant(source, kind, edit, bytes(data)))
    return out


INTEGER_SOURCES = SOURCES[:2]


def integer_header_mutants() -> list[Mutant]:
    """Header words of the integer-format files set to 1 and one below their value: points,
    analog samples per frame, last frame and data start (a data start the header alone
    declares was believed for integer files, and every sample moved)."""
    out = []
    for source in (p for p in INTEGER_SOURCES if p.is_file()):
        original = source.read_bytes()
        for at in (2, 4, 8, 16):
            old = struct.unpack_from("<H", original, at)[0]
            for value in sorted({1, max(old - 1, 0)} - {old}):
                data = bytearray(original)
                struct.pack_into("<H", data, at, value)
                out.append(Mutant(source, "integer-header", f"header word at {at}: {old} -> {value}", bytes(data)))
    return out


@functools.lru_cache(maxsize=8)
def _source_take(path: Path):
    return read_take(path)


def _samples_kept(source_take, mutant_take, back) -> tuple[bool, str]:
    """Samples observed in both the source and the mutant, of labels both have, are the source's
    (a flipped data byte may change one frame; more is garbage), and every sample observed in the
    mutant is written back bit for bit."""
    wanted = [label for label in mutant_take.labels if label in source_take.labels]
    if mutant_take.n_frames != source_take.n_frames or not wanted:
        return True, ""  # a refused-or-renamed layout is judged by the write-back check only
    src = source_take.positions[:, [source_take.labels.index(x) for x in wanted]]
    mut = mutant_take.positions[:, [mutant_take.labels.index(x) for x in wanted]]
    both = ~np.isnan(src).any(-1) & ~np.isnan(mut).any(-1)
    moved = both & (np.abs(src - mut).max(-1, initial=0.0) > 1e-3)
    if moved.any(axis=1).sum() > 1:
        return False, f"{int(moved.sum())} observed samples moved in {int(moved.any(axis=1).sum())} frames"
    return True, ""


def check_mutant(mutant: Mutant, folder: Path) -> tuple[str, str]:
    """("filled" | "refused" | "FAILED", detail). A failure is a message that is not one line
    naming the file, an exception other than a C3DError, or samples changed."""
    path = folder / f"{mutant.source.stem}.c3d"
    path.write_bytes(mutant.data)
    target = folder / "out" / path.name
    target.parent.mkdir(exist_ok=True)
    try:
        take = read_take_isolated(path, timeout_s=TIMEOUT_S)
        result = LinearInterpolationFiller().fit().fill(take)
        write_filled_c3d_isolated(path, result.take, target, timeout_s=TIMEOUT_S)
        back = read_take(target, take.marker_set)  # our own output: safe to read in this process
    except C3DError as exc:
        message = str(exc)
        if "\n" in message or not message.startswith(str(path)):
            return "FAILED", f"not one line naming the file: {message[:300]!r}"
        if len(message) > 400:
            return "FAILED", f"a message of {len(message)} characters: {message[:300]!r}"
        return "refused", message[len(str(path)) + 2 :]
    except Exception as exc:  # anything else is what the fuzz looks for
        return "FAILED", f"{type(exc).__name__}: {str(exc)[:300]}"
    observed = take.observed
    written = back.positions[observed]
    as_read = take.positions[observed]  # integer data come back as the float32 the file now stores
    if not (np.array_equal(written, as_read) or np.array_equal(written, as_read.astype(np.float32))):
        return "FAILED", "observed samples not written back bit for bit"
    ok, why = _samples_kept(_source_take(mutant.source), take, back)
    return ("filled", "") if ok else ("FAILED", why)


def _run(cases: list[Mutant], tmp_path: Path) -> None:
    failures = []
    for i, mutant in enumerate(cases):
        folder = tmp_path / str(i)
        folder.mkdir()
        status, detail = check_mutant(mutant, folder)
        if status == "FAILED":
            failures.append(f"{mutant.source.name} {mutant.kind} ({mutant.edit}): {detail}")
    assert not failures, "\n".join(failures)


def test_fuzz_fast(tmp_path):
    """A few dozen mutants: every kind on every available source at least once."""
    _run(mutants(40), tmp_path)


def test_fuzz_integer_header_fields(tmp_path):
    cases = integer_header_mutants()
    if not cases:
        pytest.skip("the integer-format shared files are not present")
    _run(cases, tmp_path)


@pytest.mark.slow
def test_fuzz_slow(tmp_path):
    _run(mutants(400, seed=SEED + 1), tmp_path)
