"""check-config against the seeded fuzz corpus and NaN in every float key, for two code trees.

    .venv/bin/python benchmarks/bench_config_fuzz.py [--before /work/main] [--after .]

Each tree gets the corpus of tests/config_fuzz.py generated from its own
etc/rams.toml (same seed, so the same mutations) and NaN in each of its own
float keys. Each case runs as a real ``python -m rams_daemon check-config FILE``
subprocess (10 s limit) with PYTHONPATH set to the tree under test, counted as
exit 0, exit 78, traceback, hang (killed at the limit) or other exit status.
Besides the corpus it tries a FIFO, /dev/zero, /dev/urandom and a directory.
Prints the two trees side by side.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO))
import config_fuzz  # noqa: E402

FLOAT_KEYS = """
import dataclasses, typing
from rams_daemon.config import Config
def walk(cls, prefix=""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from walk(hints[f.name], prefix + f.name + ".")
        elif hints[f.name] is float:
            yield prefix + f.name
print("\\n".join(walk(Config)))
"""


def float_keys(tree: Path) -> list[str]:
    """The float keys of the tree's own Config."""
    out = subprocess.run(
        [sys.executable, "-c", FLOAT_KEYS],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": str(tree)},
        cwd=tree,
    ).stdout
    return out.split()


def outcome(tree: Path, path: Path) -> str:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    # the configuration alone: trees that load the models in check-config skip that here
    skip = ["--no-models"] if "--no-models" in (tree / "rams_daemon" / "cli.py").read_text() else []
    try:
        res = subprocess.run(
            [sys.executable, "-m", "rams_daemon", "check-config", str(path), *skip],
            capture_output=True,
            text=True,
            timeout=10,
            env=env,
            cwd=tree,
        )
    except subprocess.TimeoutExpired:
        return "hang"
    if "Traceback" in res.stderr:
        return "traceback"
    return {0: "exit 0", 78: "exit 78"}.get(res.returncode, f"exit {res.returncode}")


def build(d: Path, tree: Path) -> tuple[list[tuple[str, Path]], list[Path]]:
    corpus = []
    for i, (name, data, _must) in enumerate(config_fuzz.cases(default_file=tree / "etc" / "rams.toml")):
        p = d / f"case{i}.toml"
        p.write_bytes(data)
        corpus.append((name, p))
    fifo = d / "fifo.toml"
    os.mkfifo(fifo)
    (d / "dir.toml").mkdir()
    corpus += [
        ("FIFO", fifo),
        ("/dev/zero", Path("/dev/zero")),
        ("/dev/urandom", Path("/dev/urandom")),
        ("directory", d / "dir.toml"),
    ]
    nan_files = []
    for key in float_keys(tree):
        table, _, name = key.rpartition(".")
        p = d / f"nan-{key}.toml"
        p.write_text(f"[{table}]\n{name} = nan\n")
        nan_files.append(p)
    return corpus, nan_files


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", type=Path, default=Path("/work/main"))
    ap.add_argument("--after", type=Path, default=REPO)
    args = ap.parse_args()
    rows = {}
    for label, tree in (("before", args.before), ("after", args.after)):
        with tempfile.TemporaryDirectory() as tmp:
            corpus, nan_files = build(Path(tmp), tree)
            with ThreadPoolExecutor(2) as pool:
                fuzz = list(pool.map(lambda c, tree=tree: (c[0], outcome(tree, c[1])), corpus))
                nan = list(pool.map(lambda p, tree=tree: outcome(tree, p), nan_files))
        rows[label] = (Counter(o for _n, o in fuzz), nan.count("exit 0"), fuzz, len(nan_files))
    print(f"corpus: {len(corpus)} cases per tree")
    print(f"{'':28}{'before':>10}{'after':>10}")
    print(f"{'float keys':28}{rows['before'][3]:>10}{rows['after'][3]:>10}")
    print(f"{'float keys accepting nan':28}{rows['before'][1]:>10}{rows['after'][1]:>10}")
    for kind in ("exit 0", "exit 78", "traceback", "hang"):
        print(f"{'fuzz ' + kind:28}{rows['before'][0][kind]:>10}{rows['after'][0][kind]:>10}")
    others = {k for label in rows for k in rows[label][0]} - {"exit 0", "exit 78", "traceback", "hang"}
    for kind in sorted(others):
        print(f"{'fuzz ' + kind:28}{rows['before'][0][kind]:>10}{rows['after'][0][kind]:>10}")
    for label in rows:
        bad = [n for n, o in rows[label][2] if o in ("traceback", "hang")]
        print(f"{label}: traceback/hang on: {'; '.join(b[:60] for b in bad[:12]) or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
