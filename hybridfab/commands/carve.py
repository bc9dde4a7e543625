"""``hybridfab carve [CARVE.toml] --out DIR [flags]``: carve a logo onto a part's surface."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hybridfab.cli import positive_float


def _xyz(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(t) for t in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected x,y,z in mm, got {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers x,y,z, got {text!r}")
    return vals


def register(sub) -> None:
    p = sub.add_parser(
        "carve", help="carve an image or SVG onto the curved surface of a part (5-axis G-code)",
        description="Map a logo (PNG/JPG/SVG) onto the reachable surface of a part by flattening "
                    "(or orthogonal projection), with the tool along the surface normal, and write "
                    "DIR/carve.gcode, DIR/path.csv, DIR/carve.json and DIR/report.html. Give a carve "
                    "TOML job, flags, or both (flags override the file).")
    p.add_argument("job", nargs="?", help="carve job TOML (see docs/pipeline/carve.md)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--mesh", help="part mesh (STL/OBJ/3MF); without --layout its coordinates are its "
                                  "place on the bed")
    p.add_argument("--layout", metavar="FILE",
                   help="layout.json or plan.json of the print job: the part's pose (and mesh) on the bed")
    p.add_argument("--part", metavar="NAME[#COPY]",
                   help="the placed part of --layout to carve, e.g. tower#2 (default: the file's only part)")
    p.add_argument("--image", help="logo: PNG/JPG or SVG")
    p.add_argument("--text", help="text to carve instead of an image, e.g. 'SN {copy:03d}' (placeholders "
                                  "{copy}, {part}, {date})")
    p.add_argument("--height-mm", type=positive_float, help="the text's cap height (default 5)")
    p.add_argument("--font", choices=("single", "outline"),
                   help="single-stroke Hershey font (default: one groove per stroke) or outline font")
    p.add_argument("--width-mm", type=positive_float, help="width of the carved logo (inked bounding box)")
    p.add_argument("--at", type=_xyz, help="surface point x,y,z under the logo's centre (default: top)")
    p.add_argument("--angle", type=float, help="in-plane rotation of the logo, degrees CCW from +X")
    p.add_argument("--depth-mm", type=float, help="groove depth along the tool axis (default 0.3)")
    p.add_argument("--spacing-mm", type=positive_float, help="path point spacing (default 0.5)")
    p.add_argument("--projection", choices=("flatten", "orthogonal"), help="mapping used for the G-code")
    p.add_argument("--surface", choices=("as-printed", "mesh"),
                   help="measure the depth from the printed layers (default for a part of a plan.json: "
                        "the placed part is sliced again with the plan's settings) or from the mesh")
    p.add_argument("--flatten-solver", help="flatten solver name or a comma-separated chain")
    p.add_argument("--machine", help="machine profile name or TOML (default hybrid-gantry)")
    p.add_argument("--paths", choices=("contours", "edges", "centerline"),
                   help="raster to paths: outlines (default), the thesis' edge pixels, centre lines")
    p.add_argument("--threshold", type=float, help="gray level below which a pixel is ink (default Otsu)")
    p.add_argument("--invert", action="store_true", default=None, help="light ink on a dark background")
    p.add_argument("--order-solver", help="TSP solver ordering the polylines (default two_opt)")
    p.add_argument("--feed-mode", choices=("inverse_time", "units_per_minute"),
                   help="G93 inverse-time (default) or G94 units per minute")
    p.add_argument("--time-limit", type=positive_float, help="seconds per solver call (default 30)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and the PNGs")
    p.set_defaults(func=run)


def run(args) -> int:
    from hybridfab.config import from_dict
    from hybridfab.config.carve import CarveJob, load_job
    from hybridfab.errors import UserError
    from hybridfab.output import output_dir
    from hybridfab.progress import progress
    from hybridfab.subtractive.carve import run_job, write_outputs
    from hybridfab.subtractive.placement import parse_part_spec

    chain = None
    if args.flatten_solver:
        names = [n.strip() for n in args.flatten_solver.split(",") if n.strip()]
        chain = names[0] if len(names) == 1 else names
    overrides = {"mesh": args.mesh, "image": args.image, "text": args.text, "height_mm": args.height_mm,
                 "font": args.font, "width_mm": args.width_mm, "at": args.at,
                 "angle_deg": args.angle, "depth_mm": args.depth_mm, "spacing_mm": args.spacing_mm,
                 "projection": args.projection, "surface": args.surface, "flatten_solver": chain, "machine": args.machine,
                 "paths": args.paths, "threshold": args.threshold, "invert": args.invert,
                 "order_solver": args.order_solver, "feed_mode": args.feed_mode,
                 "time_limit_s": args.time_limit}
    if args.layout or args.part:
        part = {"layout": str(Path(args.layout).resolve())} if args.layout else {}
        if args.part:
            name, copy = parse_part_spec(args.part)
            part.update({"name": name, "copy": copy})
        overrides["part"] = part
    if args.text is not None and args.image is None:
        overrides["image"] = ""           # --text replaces the job file's image
    elif args.image is not None and args.text is None:
        overrides["text"] = ""
    if args.job:
        job = load_job(args.job, overrides)
        if job.part is not None and not job.part.layout:
            raise UserError("--part needs --layout FILE (or [part] layout = ... in the job)")
    else:
        if args.part and not args.layout:
            raise UserError("--part needs --layout FILE (the layout.json or plan.json the part is placed in)")
        if not (args.mesh or args.layout) or not (args.image or args.text):
            raise UserError("give a carve job TOML, or --image (or --text) with --mesh or --layout")
        job = from_dict(CarveJob, {k: v for k, v in overrides.items() if v is not None}, "carve flags")
    output_dir(args.out)   # fail before the work, not after it
    surface, printed = None, None
    if job.part is not None and job.surface != "mesh":
        printed, why = printed_part(job)
        if printed is None:
            if job.surface == "as-printed":
                raise UserError(f"surface = as-printed: {why}; give the plan.json of 'hybridfab plan', or "
                                f"--surface mesh")
            print(f"warning: {why}: the depth is measured from the mesh (--surface mesh says so "
                  f"without this warning)", file=sys.stderr)
        else:
            from hybridfab.subtractive.as_printed import as_printed_mesh

            surface = as_printed_mesh(printed)
    elif job.surface == "as-printed":
        raise UserError("surface = as-printed needs the print job: carve a placed part of a plan "
                        "(--layout plan.json --part NAME, or [part]), or use --surface mesh")
    with progress("carving", total=5) as advance:
        out = run_job(job, progress=advance, surface=surface, printed=printed)
        if printed is not None:
            out.summary["surface"]["sliced_with"] = why
        files = write_outputs(out, args.out, report=not args.no_report)
        advance(1, "done")
    s = out.summary
    m = s["projection_metrics"]

    def err(name):
        d = m.get(name, {})
        return "n/a" if "error" in d else f"mean {d['mean_abs_error_mm']:.2e} / max {d['max_abs_error_mm']:.2e} mm"

    print(f"carve: {s['point_count']} points, carve {s['carve_length_mm']:.1f} mm, pen-up "
          f"{s['penup_length_mm']:.1f} mm, {s['lifts']} lifts ({s['order_solver']})")
    print(f"length error at {job.spacing_mm:g} mm spacing: flatten {err('flatten')}; "
          f"orthogonal {err('orthogonal')}")
    for line in depth_lines(s.get("depth")):
        print(line)
    print(f"wrote {', '.join(str(args.out / f) for f in files.values() if isinstance(f, str))}")
    return 0


def depth_lines(depth: dict | None) -> list[str]:
    """The carve summary's depth report: one line per mapping, the program's marked."""
    from hybridfab.subtractive.as_printed import describe

    if not depth:
        return ["depth: not measured against printed layers (the part is not from a plan, or --surface mesh)"]
    out = [f"depth along the tool axis (asked {depth['requested_mm']:g} mm), against the printed beads:"]
    for key, label in (("as_printed", "as-printed mapping"), ("stl", "STL mapping")):
        if depth.get(key) is not None:
            mark = " (the program)" if depth["program"] == key else ""
            out.append("  " + describe(depth[key], label + mark))
    return out


def printed_part(job):
    """(the placed part of ``job.part`` sliced again as the plan sliced it, in the bed frame, or
    None; why not). The settings: plan.json's ``slicing`` record, else the ``[slicing]`` of the
    job file plan.json names as its ``source``; layout.json files record neither."""
    import json

    from hybridfab.additive.slicing import slice_mesh
    from hybridfab.additive.slicing.sections import layer_heights
    from hybridfab.config.slicing import SliceSettings
    from hybridfab.machine import load_machine
    from hybridfab.mesh import load_mesh
    from hybridfab.progress import progress
    from hybridfab.subtractive.placement import read_placed_part

    placed = read_placed_part(job.part.layout, job.part.name, job.part.copy)
    src = Path(placed.source)
    data = json.loads(src.read_text(encoding="utf-8"))
    settings, origin = None, ""
    record = data.get("slicing") if isinstance(data, dict) else None
    if isinstance(record, dict) and isinstance(record.get("settings"), dict):
        table = (record.get("parts") or {}).get(placed.name) or record["settings"]
        settings, origin = SliceSettings.from_dict(table, f"{src.name} slicing"), f"{src.name}'s slicing record"
    elif isinstance(data, dict) and data.get("source") and "layout" in data:
        from hybridfab.additive.plan import part_settings
        from hybridfab.config.job import load_job

        path = Path(data["source"])
        path = path if path.is_absolute() or path.is_file() else src.parent / path
        if not path.is_file():
            return None, f"{src.name} records no slicing settings and its job file {data['source']} is not there"
        pjob = load_job(path)
        per = part_settings(pjob)
        spec = next((i for i, p in enumerate(pjob.parts) if p.label == placed.name), None)
        settings, origin = per.get(spec, pjob.slicing), f"the [slicing] of {path.name}"
    if settings is None:
        return None, f"{src.name} does not say how its parts are sliced"
    machine = load_machine(data.get("machine") or job.machine)
    mesh = load_mesh(placed.mesh, scale=placed.scale, solid=True).mesh
    mesh.apply_transform(placed.pose)
    name = placed.label
    if settings.engine == "prusaslicer":
        from hybridfab.additive.prusaslicer import slice_part

        part = slice_part(mesh, settings, machine, name)
    else:
        n = len(layer_heights(float(mesh.bounds[1][2]), settings.layer_height_mm, settings.first_layer_height_mm))
        with progress(f"slicing {name} ({origin})", n) as advance:
            part = slice_mesh(mesh, settings, machine, name=name, progress=advance, cooling=False)
    return part, origin
