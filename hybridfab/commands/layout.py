"""``hybridfab layout JOB.toml --out DIR``: orientation, footprints, strategy and packing.

Writes DIR/layout.json, DIR/layout.png (top view), DIR/convergence.png and the placed parts as
DIR/plate.3mf and DIR/plate.stl.
"""

from __future__ import annotations

import json
import sys


def register(sub) -> None:
    p = sub.add_parser("layout", help="lay parts out on the bed (orient, strategy, pack)",
                       description="Orient every part of a job, choose the print strategy, and "
                                   "pack the collision regions on the bed minimising the tour "
                                   "over their centres. Writes layout.json, layout.png, "
                                   "convergence.png, plate.3mf and plate.stl into --out.")
    add_job_arguments(p)
    p.add_argument("--out", required=True, help="output folder (created if needed)")
    p.add_argument("--threads", type=int, default=1, help="solver threads (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary (warnings still shown)")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.additive.layout import plan_layout, write_plate
    from hybridfab.errors import UserError
    from hybridfab.output import output_dir
    from hybridfab.progress import progress
    from hybridfab.report.layout_plots import plot_convergence, plot_layout

    job = load_job_or_plate(args)
    if args.threads < 1:
        raise UserError(f"--threads must be at least 1, got {args.threads}")
    out = output_dir(args.out)
    with progress("layout", total=len(job.parts) + 2, quiet=args.quiet) as advance:
        from hybridfab.hybrid import carving_head_room

        room = carving_head_room(job, job.load_machine())
        layout = plan_layout(job, progress=advance, threads=args.threads, head_room=room or None)
        advance(0, "writing outputs")
        (out / "layout.json").write_text(json.dumps(layout.to_dict(), indent=1))
        plot_layout(layout, out / "layout.png")
        plot_convergence(layout.results, out / "convergence.png")
        write_plate(layout, out)
        advance(1)
    for w in layout.warnings:     # warnings go to stderr, --quiet or not
        print(f"warning: {w}", file=sys.stderr)
    carved = sum(len(p.carve) * p.copies for p in job.parts)
    if carved:
        print(f"warning: the job's {carved} carving(s) ([[parts.carve]]) are not cut by 'hybridfab layout' (the "
              f"layout keeps room for the head around them); 'hybridfab plan' prints the plate and carves them", file=sys.stderr)
    if not args.quiet:
        r = layout.pack_result
        print(f"{len(layout.parts)} parts, strategy {layout.strategy.name}: {layout.strategy.reason}")
        if r is not None:
            print(r.summary())
        print(f"wrote {out}/layout.json, layout.png, convergence.png, plate.3mf, plate.stl")
    return 0


def load_job_or_plate(args):
    """The job of ``args.job``: a job TOML, or a 3MF plate (every object a part); ``--machine``
    and ``--keep-placement`` override the job's."""
    import dataclasses
    from pathlib import Path

    from hybridfab.config.job import load_job, plate_job

    if Path(args.job).suffix.lower() == ".3mf":
        job = plate_job(args.job, args.machine or "desktop", keep_placement=args.keep_placement)
    else:
        job = load_job(args.job)
        if args.machine:
            job = job.replace(machine=args.machine)
        if args.keep_placement:
            job = job.replace(layout=dataclasses.replace(job.layout, keep_placement=True))
    return job


def add_job_arguments(p) -> None:
    p.add_argument("job", help="job file (TOML), or a 3MF plate: every object of it becomes a part")
    p.add_argument("--machine", help="machine profile name or TOML path (default: the job's; desktop for a 3MF)")
    p.add_argument("--keep-placement", action="store_true",
                   help="keep the parts where the files put them (no orientation, no packing)")
