"""What a compiled per-sample core would buy: the same Python modules compiled with mypyc
in a copy of this checkout, against this checkout as it is. An experiment for issue 16's
goal (a companion at or below the bare echo), not a build of the product. Figures only,
never asserts.

    pip install mypy     # mypyc comes with it; a C compiler and Python's headers are needed
    python benchmarks/compiled_core.py [--rounds N] [--e2e-pairs K] [--e2e-seconds S]
                                       [--tests] [--modules M ...] [--keep DIR]

Steps: copy the checkout (without .git and the virtual environment) to a scratch folder;
compile `--modules` there in place (`mypyc --ignore-missing-imports`, the other modules
stay interpreted); then, interleaved, `bench_sample.py`'s whole-sample CPU (`--rounds`
runs of each tree) and `--e2e-pairs` runs of `e2e.py --rates 400` on each tree (the
companion and the echo side by side). `--tests` runs tests/unit against the compiled copy
and counts what fails there: what compiling would change in behaviour, e.g. a type error
raised at a function's boundary where the interpreted code counts the bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
# Not copied: what is not the checkout's (the tests read its docs, patches and deploy files).
NOT_COPIED = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.so", "build",
                                    ".hypothesis", ".pytest_cache", ".ruff_cache")
# The per-sample path's pure modules that mypyc compiles as they are (the node's shell
# does not type-check strictly enough yet; see docs/performance.md).
CORE_MODULES = ("delay", "plant", "pipeline", "mixer", "pwm", "tracking", "angle",
                "supervisor", "control/sdre", "control/base", "link/stalls",
                "link/catch_up", "link/loop_stats", "link/link_watch")
_SAMPLE = """
import json, sys
import bimppi_link.delay as d
import bench_sample
r = bench_sample.measure({samples}, {repeat}, 10.0)
if "error" in r:
    sys.exit(r["error"])
print(json.dumps({{"compiled": not d.__file__.endswith(".py"), "p50_us": r["p50_us"]}}))
"""


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(tree), str(tree / "benchmarks")])
    return env


def compiled_copy(dest: Path, modules: tuple[str, ...]) -> Path:
    """The checkout copied to `dest` with `modules` compiled in place; `dest`."""
    shutil.copytree(REPO, dest, ignore=NOT_COPIED, dirs_exist_ok=True)
    paths = [f"bimppi_link/{m}.py" for m in modules]
    done = subprocess.run([sys.executable, "-m", "mypyc", "--ignore-missing-imports", *paths],
                          cwd=dest, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit("mypyc failed:\n" + (done.stdout + done.stderr)[-3000:])
    return dest


def sample_cpu(tree: Path, samples: int, repeat: int) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-c", _SAMPLE.format(samples=samples,
                                                               repeat=repeat)],
                         cwd=tree, env=_env(tree), capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench_sample in {tree} failed: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def e2e_row(tree: Path, seconds: float) -> dict[str, Any]:
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        subprocess.run([sys.executable, str(tree / "benchmarks" / "e2e.py"), "--rates", "400",
                        "--seconds", f"{seconds:g}", "--json", f.name], cwd=tree,
                       env=_env(tree), check=True, capture_output=True)
        return json.loads(Path(f.name).read_text())[0]


def unit_tests(tree: Path) -> tuple[int, int, list[str]]:
    """tests/unit run in `tree`: `tally` of its output."""
    out = subprocess.run([sys.executable, "-m", "pytest", "tests/unit", "-q", "-n", "1",
                          "-p", "no:cacheprovider"], cwd=tree, env=_env(tree),
                         capture_output=True, text=True)
    return tally(out.stdout)


def tally(pytest_output: str, top: int = 8) -> tuple[int, int, list[str]]:
    """(passed, failed, the `top` commonest error lines as "N x line") of a pytest run's
    output: the counts from its last line, the errors from its `E   ...Error: ...` lines."""
    lines = pytest_output.strip().splitlines()
    last = lines[-1] if lines else ""
    passed = int(m.group(1)) if (m := re.search(r"(\d+) passed", last)) else 0
    failed = int(m.group(1)) if (m := re.search(r"(\d+) failed", last)) else 0
    errors: dict[str, int] = {}
    for line in lines:
        if line.startswith("E ") and "Error" in line:
            key = line[1:].strip()
            errors[key] = errors.get(key, 0) + 1
    ranked = sorted(errors.items(), key=lambda kv: -kv[1])[:top]
    return passed, failed, [f"{n} x {e}" for e, n in ranked]


def _spread(values: list[float]) -> str:
    return f"{statistics.median(values):6.1f} [{min(values):.1f}, {max(values):.1f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=3, help="bench_sample runs of each tree")
    p.add_argument("--samples", type=int, default=3000)
    p.add_argument("--e2e-pairs", type=int, default=0, help="e2e.py runs of each tree")
    p.add_argument("--e2e-seconds", type=float, default=30.0)
    p.add_argument("--tests", action="store_true", help="tests/unit on the compiled copy")
    p.add_argument("--modules", nargs="+", default=list(CORE_MODULES))
    p.add_argument("--keep", type=Path, default=None, help="build the copy here and keep it")
    args = p.parse_args()
    try:
        import mypyc  # noqa: F401
    except ImportError:
        raise SystemExit("mypyc is not installed: pip install mypy") from None
    scratch = args.keep or Path(tempfile.mkdtemp(prefix="bimppi-compiled-"))
    try:
        compiled = compiled_copy(scratch, tuple(args.modules))
        trees = {"interpreted": REPO, "compiled": compiled}
        cpu: dict[str, list[float]] = {name: [] for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                r = sample_cpu(tree, args.samples, 3)
                if r["compiled"] != (name == "compiled"):
                    raise SystemExit(f"the {name} run imported the wrong build")
                cpu[name].extend(r["p50_us"])
        print(f"compiled: {' '.join(args.modules)}")
        print("bench_sample.py, CPU per sample, p50 of each round (median [min, max]):")
        for name in trees:
            print(f"  {name:12s} {_spread(cpu[name])} us")
        for i in range(args.e2e_pairs):
            for name, tree in trees.items():
                row = e2e_row(tree, args.e2e_seconds)
                c, e, ratio = row["companion"], row["echo"], row["ratio"]
                if "error" in c or "error" in e:
                    print(f"e2e 400 Hz pair {i + 1}, {name}: "
                          f"{c.get('error') or e.get('error')}")
                    continue
                print(f"e2e 400 Hz pair {i + 1}, {name:12s} companion "
                      f"{c['cpu_us_per_answer']:4.0f} us/answer p50 {c['p50_ms']:.2f} ms "
                      f"skipped {c['skipped']}; echo {e['cpu_us_per_answer']:4.0f} us/answer "
                      f"p50 {e['p50_ms']:.2f} ms; ratio CPU {ratio['cpu_us_per_answer']:.2f}x "
                      f"p50 {ratio['p50_ms']:.2f}x", flush=True)
        if args.tests:
            passed, failed, top = unit_tests(compiled)
            print(f"tests/unit on the compiled copy: {passed} passed, {failed} failed")
            for line in top:
                print(f"  {line}")
    finally:
        if args.keep is None:
            shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
