"""``hybridfab layout JOB.toml --out DIR``: orientation, footprints, strategy and packing.

Writes DIR/layout.json, DIR/layout.png (top view), DIR/convergence.png and the placed parts as
DIR/plate.3mf and DIR/plate.stl.
"""

from __future__ import annotations

import json


def register(sub) -> None:
    p = sub.add_parser("layout", help="lay parts out on the bed (orient, strategy, pack)",
                       description="Orient every part of a job, choose the print strategy, and "
                                   "pack the collision regions on the bed minimising the tour "
                                   "over their centres. Writes layout.json, layout.png, "
                                   "convergence.png, plate.3mf and plate.stl into --out.")
    p.add_argument("job", help="job file (TOML)")
    p.add_argument("--out", required=True, help="output folder (created if needed)")
    p.add_argument("--threads", type=int, default=1, help="solver threads (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.additive.layout import plan_layout, write_plate
    from hybridfab.config.job import load_job
    from hybridfab.errors import UserError
    from hybridfab.output import output_dir
    from hybridfab.progress import progress
    from hybridfab.report.layout_plots import plot_convergence, plot_layout

    job = load_job(args.job)
    if args.threads < 1:
        raise UserError(f"--threads must be at least 1, got {args.threads}")
    out = output_dir(args.out)
    with progress("layout", total=len(job.parts) + 2, quiet=args.quiet) as advance:
        layout = plan_layout(job, progress=advance, threads=args.threads)
        advance(0, "writing outputs")
        (out / "layout.json").write_text(json.dumps(layout.to_dict(), indent=1))
        plot_layout(layout, out / "layout.png")
        plot_convergence(layout.results, out / "convergence.png")
        write_plate(layout, out)
        advance(1)
    if not args.quiet:
        r = layout.pack_result
        print(f"{len(layout.parts)} parts, strategy {layout.strategy.name}: {layout.strategy.reason}")
        if r is not None:
            print(r.summary())
        for w in layout.warnings:
            print(f"warning: {w}")
        print(f"wrote {out}/layout.json, layout.png, convergence.png, plate.3mf, plate.stl")
    return 0
