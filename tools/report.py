"""Build the report (``make report``): execute every notebook in order, each in a fresh kernel,
in place (the committed notebooks carry these outputs), write the README's "Results at a glance"
from the notebooks' findings, then export HTML into build/report/ with an index linking each
notebook and every figure.

The notebooks do not read each other's outputs (01 data/sim/sensors and data/real, 02
data/sim/vive_leica, 03 data/sim/uncertainty, 04 and 05 data/thesis — 05 writes and reads its own
build/sim05 —, 06 data/imported; each writes its own figures, named after it), so they run side by
side, ``--jobs`` at a time (default: the CPUs this process may use), each in a process and a kernel
of its own, the longest first; every output is what a run one after the other writes.

Usage: ``python tools/report.py [--only 04] [--no-execute] [--jobs N]``. With ``--no-execute`` the
committed notebooks' outputs are used as they are (the README table is still regenerated from them).
"""

from __future__ import annotations

import argparse
import html
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # jou_lib from this checkout, also without the editable install
from jou_lib.fpenv import apply_pinned_environment  # noqa: E402

_CALLERS = dict(os.environ)
PINNED = apply_pinned_environment(override=True)  # before numpy loads anywhere; every kernel started below inherits it
REPLACED = {k: _CALLERS[k] for k in PINNED if k in _CALLERS}  # the caller's values the pin replaced

import nbformat  # noqa: E402
from nbclient import NotebookClient  # noqa: E402
from nbconvert import HTMLExporter  # noqa: E402

from jou_lib.report import collect_findings, findings_table, replace_section  # noqa: E402

NOTEBOOKS = ROOT / "notebooks"
FIGURES = ROOT / "figures"
OUT = ROOT / "build" / "report"
README = ROOT / "README.md"


def execute(path: Path) -> float:
    """Run a notebook top to bottom in a fresh kernel with cwd notebooks/; write it back normalised."""
    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    client = NotebookClient(
        nb, timeout=3600, kernel_name="python3", record_timing=False, resources={"metadata": {"path": str(path.parent)}},
        coalesce_streams=True,  # one stdout output per cell, however the kernel's flushes split it in time
    )
    client.execute()
    nbformat.write(nb, path)
    # normalise as committed: outputs and counts kept, volatile metadata stripped, and the kernel's
    # Python patch version (3.11.7 here, 3.11.9 on the next machine) and an earlier papermill run's timings are no part of it
    subprocess.run([sys.executable, "-m", "nbstripout", "--keep-output", "--keep-count",
                    "--extra-keys", "metadata.language_info.version metadata.papermill cell.metadata.papermill", str(path)], check=True)
    return time.perf_counter() - t0


#: The notebooks' usual running times, longest first (they start in this order: the longest does
#: not start last); a notebook not named here starts after these.
LONGEST_FIRST = ["05", "03", "01", "06", "02", "04"]


def execute_all(paths: list[Path], jobs: int) -> None:
    """Execute the notebooks ``jobs`` at a time, each by ``report.py --execute-one`` in a process of
    its own (a kernel of its own, as :func:`execute` one after the other)."""
    order = sorted(paths, key=lambda p: (LONGEST_FIRST.index(p.name[:2]) if p.name[:2] in LONGEST_FIRST else len(LONGEST_FIRST), p.name))

    def one(path: Path) -> None:
        print(f"report: {path.name} ...", flush=True)
        subprocess.run([sys.executable, __file__, "--execute-one", str(path)], check=True)

    with ThreadPoolExecutor(max(1, jobs)) as pool:
        for future in [pool.submit(one, p) for p in order]:
            future.result()  # a notebook that fails stops the report (CalledProcessError)


def write_findings(paths: list[Path], readme: Path = README) -> bool:
    """Rewrite the README's findings table from the notebooks' checked outputs; True if it changed."""
    old = readme.read_text(encoding="utf-8")
    new = replace_section(old, findings_table(collect_findings(paths)))
    if new != old:
        readme.write_text(new, encoding="utf-8")
    return new != old


def title_of(path: Path) -> str:
    nb = nbformat.read(path, as_version=4)
    first = nb.cells[0].source.splitlines()[0] if nb.cells else path.stem
    return first.lstrip("# ").strip()


def export(paths: list[Path], out: Path = OUT) -> None:
    out.mkdir(parents=True, exist_ok=True)
    exporter = HTMLExporter(template_name="lab")
    for path in paths:
        body, _ = exporter.from_filename(str(path))
        (out / f"{path.stem}.html").write_text(body, encoding="utf-8")
    if (out / "figures").exists():
        shutil.rmtree(out / "figures")
    shutil.copytree(FIGURES, out / "figures")
    items = "\n".join(f'<li><a href="{p.stem}.html">{html.escape(title_of(p))}</a></li>' for p in paths)
    figs = "\n".join(
        f'<figure><a href="figures/{f.name}"><img src="figures/{f.name}" alt="{f.stem}" width="360"></a>'
        f'<figcaption>{f.stem} (<a href="figures/{f.stem}.pdf">PDF</a>)</figcaption></figure>'
        for f in sorted((out / "figures").glob("*.png"))
    )
    (out / "index.html").write_text(
        f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>jou — report</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}}
figure{{display:inline-block;margin:.5em;vertical-align:top}}figcaption{{font-size:small}}</style></head>
<body><h1>jou — odometry uncertainty of a wheeled robot</h1>
<p>The report's notebooks, executed top to bottom by <code>make report</code>, and every figure they saved.</p>
<h2>Notebooks</h2><ol>
{items}
</ol><h2>Figures</h2>
{figs}
</body></html>
""",
        encoding="utf-8",
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="notebook numbers to run, e.g. 04")
    ap.add_argument("--no-execute", action="store_true", help="only export the committed notebooks")
    ap.add_argument("--out", type=Path, default=OUT, help="the report folder (default build/report)")
    ap.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)),
                    help="notebooks executed side by side (default: the CPUs this process may use)")
    ap.add_argument("--execute-one", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.execute_one:
        print(f"report: {args.execute_one.name} ran in {execute(args.execute_one):.0f} s", flush=True)
        return 0
    paths = sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))
    if not args.no_execute:
        replaced = f" (replacing the caller's {' '.join(f'{k}={v!r}' for k, v in REPLACED.items())})" if REPLACED else ""
        print(f"report: floating-point environment pinned: {' '.join(f'{k}={v!r}' for k, v in PINNED.items()) or 'already set'}{replaced}", flush=True)
        run = [p for p in paths if args.only is None or p.name[:2] in args.only]
        t0 = time.perf_counter()
        execute_all(run, args.jobs)
        print(f"report: {len(run)} notebook(s) in {time.perf_counter() - t0:.0f} s, {args.jobs} at a time", flush=True)
    changed = write_findings(paths)
    print(f"report: README.md results at a glance {'updated' if changed else 'unchanged'} ({len(collect_findings(paths))} findings)")
    export(paths, args.out)
    print(f"report: {args.out.relative_to(ROOT) if args.out.is_relative_to(ROOT) else args.out.name}/index.html ({len(paths)} notebooks)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
