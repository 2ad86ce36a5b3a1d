"""Mutation fuzzer of fusion's readers (LAS/LAZ/PLY/PCD) and config loader.

Each case is a randomly mutated valid seed file, run in a worker process (forked, restarted
when it dies) with a per-case time bound and an address-space limit, so that a header claiming
10^12 points cannot allocate them. Outcomes: ``ok``, ``refused`` (a FusionError), ``crash``
(any other exception, or the worker died), ``hang`` (over the time bound), ``memory``
(MemoryError or a failed allocation). Crashing inputs are kept in ``bench_out/fuzz_cases/``.

    python scripts/fuzz.py --seconds 180
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import random
import resource
import struct
import sys
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests" / "reliability")]

INTERESTING = [0, 1, 0xFF, 0x7FFFFFFF, 0xFFFFFFFF, 2**63 - 1, 10**12]
GOOD_CONFIG = (
    "name: fz\nseed: 1\nexecutor: {type: local, workers: 2, retries: 1}\nstages:\n"
    "  scene: {type: synth}\n  align: {type: align_axes, chunk_points: 1000, "
    "inputs: {lidar: scene.lidar}}\n"
    "  metrics: {type: metrics, k: 6, inputs: {cloud: align.lidar}}\n"
)


def seeds(folder: Path) -> dict[str, bytes]:
    """Valid files to mutate, by extension-tagged name."""
    import corpus

    return {
        "las": corpus.valid_las_bytes(folder, "las", n=60),
        "laz": corpus.valid_las_bytes(folder, "laz", n=60),
        "evlr.las": corpus.valid_las_with_evlr_bytes(folder),
        "ply": corpus.valid_ply_bytes(folder),
        "ascii.ply": corpus.valid_ply_bytes(folder, ascii=True),
        "pcd": corpus.valid_pcd_bytes(folder),
        "ascii.pcd": corpus.valid_pcd_bytes(folder, "ascii"),
        "yaml": GOOD_CONFIG.encode(),
    }


def mutate(data: bytes, rng: random.Random) -> bytes:
    """1-6 random edits: byte sets, bit flips, integer fields, inserts, deletes, truncation."""
    b = bytearray(data)
    for _ in range(rng.randint(1, 6)):
        if not b:
            break
        op = rng.random()
        # header bytes are the interesting ones: bias positions towards the start
        pos = rng.randrange(min(len(b), 400)) if rng.random() < 0.7 else rng.randrange(len(b))
        if op < 0.3:
            b[pos] = rng.randrange(256)
        elif op < 0.5:
            b[pos] ^= 1 << rng.randrange(8)
        elif op < 0.7:
            size, fmt = rng.choice([(2, "<H"), (4, "<I"), (8, "<Q")])
            value = rng.choice(INTERESTING) % (1 << (8 * size))
            b[pos : pos + size] = struct.pack(fmt, value)
        elif op < 0.8:
            b[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
        elif op < 0.9:
            del b[pos : pos + rng.randint(1, 32)]
        else:
            del b[rng.randrange(len(b)) :]
    return bytes(b)


def run_case(path: Path) -> None:
    """What the CLI does with the file: read it whole and in chunks, or validate the config."""
    if path.suffix == ".yaml":
        from fusion.pipeline import load_plan

        load_plan(path)
        return
    from fusion.io import read_cloud

    if path.suffix in (".las", ".laz"):
        from fusion.io.las import iter_las_chunks, las_info, read_xyz_range

        info = las_info(path)
        for _ in iter_las_chunks(path, chunk_points=25):
            pass
        if info.point_count:
            read_xyz_range(path, 0, min(info.point_count, 1000))
    read_cloud(path)


def worker(conn: Any, memory_mb: int, stderr_path: str) -> None:
    """Run cases sent through ``conn`` until it closes; reply with (outcome, detail)."""
    limit = memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    fd = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(fd, 2)
    from fusion.errors import FusionError

    while True:
        try:
            path = conn.recv()
        except EOFError:
            return
        try:
            run_case(Path(path))
            conn.send(("ok", ""))
        except FusionError as exc:
            conn.send(("refused", type(exc).__name__))
        except MemoryError:
            conn.send(("memory", "MemoryError"))
        except Exception as exc:
            conn.send(("crash", "".join(traceback.format_exception(exc))[-2000:]))


class Worker:
    """A forked worker process and its pipe."""

    def __init__(self, memory_mb: int, stderr_path: Path) -> None:
        ctx = mp.get_context("fork")
        self.conn, child = ctx.Pipe()
        self.stderr_path = stderr_path
        self.proc = ctx.Process(target=worker, args=(child, memory_mb, str(stderr_path)))
        self.proc.start()

    def run(self, path: Path, timeout: float) -> tuple[str, str]:
        self.conn.send(str(path))
        if self.conn.poll(timeout):
            try:
                return self.conn.recv()
            except EOFError:
                pass
        else:
            self.proc.kill()
            self.proc.join()
            return "hang", f"over {timeout} s"
        self.proc.join()
        tail = self.stderr_path.read_text(errors="replace")[-1500:]
        kind = "memory" if "memory allocation" in tail or "MemoryError" in tail else "crash"
        return kind, f"worker died (exit {self.proc.exitcode}): {tail}"

    def close(self) -> None:
        self.conn.close()
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120, help="time budget")
    parser.add_argument("--case-timeout", type=float, default=10, help="seconds per case")
    parser.add_argument("--memory-mb", type=int, default=2048, help="worker address-space cap")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(REPO / "bench_out"), help="output folder")
    args = parser.parse_args(argv)
    out = Path(args.out)
    cases_dir = out / "fuzz_cases"
    cases_dir.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    work = Path(tempfile.mkdtemp(prefix="fusion-fuzz-"))
    valid = seeds(work / "seeds")
    counts: dict[str, dict[str, int]] = {k: {} for k in valid}
    findings: list[dict[str, str]] = []
    w = Worker(args.memory_mb, work / "stderr.txt")
    t0 = time.perf_counter()
    tried = 0
    while time.perf_counter() - t0 < args.seconds:
        kind = rng.choice(sorted(valid))
        data = mutate(valid[kind], rng)
        path = work / f"case.{kind}"
        path.write_bytes(data)
        outcome, detail = w.run(path, args.case_timeout)
        tried += 1
        counts[kind][outcome] = counts[kind].get(outcome, 0) + 1
        if outcome in ("crash", "hang", "memory"):
            keep = cases_dir / f"{outcome}-{tried:06d}.{kind}"
            keep.write_bytes(data)
            findings.append({"outcome": outcome, "file": str(keep), "detail": detail[-600:]})
        if not w.proc.is_alive():
            w = Worker(args.memory_mb, work / "stderr.txt")
    w.close()
    elapsed = time.perf_counter() - t0
    totals = {
        o: sum(c.get(o, 0) for c in counts.values())
        for o in ("ok", "refused", "crash", "hang", "memory")
    }
    report = {
        "cases": tried,
        "seconds": round(elapsed, 1),
        "case_timeout_s": args.case_timeout,
        "memory_mb": args.memory_mb,
        "seed": args.seed,
        "totals": totals,
        "by_format": counts,
        "findings": findings[:50],
    }
    (out / "fuzz.json").write_text(json.dumps(report, indent=2))
    print(f"cases tried: {tried} in {elapsed:.1f} s ({tried / elapsed:.1f}/s)")
    print(
        f"ok {totals['ok']}, refused (FusionError) {totals['refused']}, crashes {totals['crash']}, "
        f"hangs {totals['hang']}, memory blow-ups {totals['memory']}"
    )
    for f in findings[:10]:
        print(
            f"  {f['outcome']}: {f['file']}: {f['detail'].splitlines()[-1] if f['detail'] else ''}"
        )
    print(f"wrote {out / 'fuzz.json'}")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main())
