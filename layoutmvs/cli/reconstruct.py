"""``layoutmvs reconstruct``: metric 3D layouts of every panorama of a scene folder."""

from __future__ import annotations

import argparse
import textwrap
from typing import TYPE_CHECKING

from layoutmvs.cli.options import add_device_option, add_method_options, emit, key_value, seed_type

if TYPE_CHECKING:  # pragma: no cover
    from layoutmvs.pipeline.config import ReconstructConfig, RoomSolveConfig


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.methods.registry import available_methods, method_spec

    methods = available_methods()
    lines = [f"{m}: {method_spec(m).description}" for m in methods]
    p = sub.add_parser(
        "reconstruct",
        help="reconstruct the metric 3D layout of every panorama of a scene folder",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "For every panorama of SCENE_DIR: its 2D layout (the layout network's prediction, or "
            "--layouts DIR/<pano id>.json in HorizonNet's inference JSON format; panoramas without a file get the "
            "prediction), its K nearest source views of the same room, and one plane per layout element from "
            "--method. Writes OUT_DIR/views/<pano id>.json (camera height, floor / ceiling z, world floor polygon, "
            "world element planes), OUT_DIR/views/<pano id>.layout_depth.png (uint16 mm at the input's size) and "
            "OUT_DIR/summary.json. Everything is checked before anything runs; OUT_DIR appears only when "
            "the run is complete. A panorama that fails is listed in summary.json and the others are written "
            "(exit code 3); --strict aborts instead.",
            width=100,
        )
        + "\n\nmethods:\n  "
        + "\n  ".join(lines),
    )
    p.add_argument("scene_dir", metavar="SCENE_DIR", help="a scene folder (scene.json, rgb/, ...)")
    p.add_argument("--out", required=True, metavar="OUT_DIR", help="output folder (must not exist or be empty)")
    add_reconstruction_arguments(p, methods)
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a previous reconstruction in OUT_DIR (only one that layoutmvs wrote, holding nothing else)",
    )
    p.add_argument(
        "--no-progress", "-q", "--quiet", dest="no_progress", action="store_true", help="no progress bar on stderr"
    )
    p.add_argument(
        "--json", action="store_true", help="print the summary as one JSON object on stdout instead of the sentence"
    )
    p.set_defaults(func=_run)


def add_reconstruction_arguments(
    p: argparse.ArgumentParser, methods: list[str] | None = None, layouts: bool = True
) -> None:
    """What to reconstruct with, shared by ``reconstruct``, ``tour`` and ``batch`` (read by
    :func:`config_from_args`): ``--layouts``, ``--method``, ``--ckpt``, ``--layout-ckpt``, ``--sources``,
    ``--layout-tta``, ``--seed``, ``-o``, ``--no-semantic``, ``--strict``, the floor consensus's and the room
    solve's flags and ``--device`` (``layouts=False``: no ``--layouts``, for commands over many scenes)."""
    if methods is None:
        from layoutmvs.methods.registry import available_methods

        methods = available_methods()
    if layouts:
        p.add_argument("--layouts", default=None, metavar="DIR", help="folder of 2D layouts <pano id>.json")
    p.add_argument("--method", choices=methods, default="photometric" if "photometric" in methods else methods[0])
    p.add_argument("--ckpt", default=None, metavar="PATH", help="the method's checkpoint (methods with weights)")
    p.add_argument("--layout-ckpt", default=None, metavar="PATH", help="layout network checkpoint (default: shipped)")
    p.add_argument("--sources", type=int, default=3, metavar="K", help="source views per panorama (default 3)")
    p.add_argument(
        "--layout-tta", action="store_true", help="layout network with test-time augmentation (mirror + 3 yaw shifts)"
    )
    p.add_argument("--seed", type=seed_type, default=0, help="random seed, 0 <= SEED < 2**32 (default 0)")
    add_method_options(p, "-o height=128 -o num_hypotheses=48")
    p.add_argument("--no-semantic", action="store_true", help="do not give the scene's semantic maps to the method")
    p.add_argument("--strict", action="store_true", help="abort (writing nothing) when any panorama fails")
    p.add_argument(
        "--no-floor-consensus",
        action="store_true",
        help="measure each view's scale on its own (default: one floor / ceiling height per room across views)",
    )
    p.add_argument(
        "--consensus-tol",
        type=float,
        default=0.05,
        metavar="TOL",
        help="relative tolerance of the floor consensus, in (0, 1) (default 0.05)",
    )
    add_room_solve_arguments(p)
    add_device_option(p, "the method and the layout network")


def add_room_solve_arguments(p: argparse.ArgumentParser) -> None:
    """The room solve's flags: ``--no-room-solve``, ``--refine-poses``, ``--room-solve-loss``, ``-r KEY=VALUE``."""
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.pipeline.config import ROOM_SOLVE_LOSSES

    p.add_argument(
        "--no-room-solve",
        action="store_true",
        help="each view keeps its own walls (default: the walls of each room associated across views, measured "
        "once from every view that sees them and refined jointly with floor and ceiling)",
    )
    p.add_argument(
        "--refine-poses",
        action="store_true",
        help="the room solve also refines each view's yaw and horizontal position (poses from a phone or SfM)",
    )
    p.add_argument(
        "--room-solve-loss", choices=ROOM_SOLVE_LOSSES, default=None, help="the room solve's robust loss (soft_l1)"
    )
    p.add_argument(
        "-r",
        "--room-solve-option",
        action="append",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="a room solve setting (a RoomSolveConfig field), e.g. -r angle_tol=8 -r prior_sigma=0.1 (repeatable)",
    )


def room_solve_from_args(args: argparse.Namespace) -> RoomSolveConfig:
    """The :class:`~layoutmvs.pipeline.config.RoomSolveConfig` of the arguments of :func:`add_room_solve_arguments`."""
    from dataclasses import fields

    from layoutmvs.pipeline.config import RoomSolveConfig

    known = {f.name for f in fields(RoomSolveConfig)}
    values = dict(args.room_solve_option)
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"--room-solve-option: unknown setting(s) {unknown}; known: {', '.join(sorted(known))}")
    if args.no_room_solve:
        values["enabled"] = False
    if args.refine_poses:
        values["refine_poses"] = True
    if args.room_solve_loss is not None:
        values["loss"] = args.room_solve_loss
    return RoomSolveConfig(**values)


def config_from_args(args: argparse.Namespace) -> ReconstructConfig:
    """The :class:`~layoutmvs.pipeline.config.ReconstructConfig` of :func:`add_reconstruction_arguments`'s
    arguments (and ``reconstruct``'s ``--overwrite``)."""
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.pipeline.config import ConsensusConfig, ReconstructConfig

    return ReconstructConfig(
        method=args.method,
        options=dict(args.option),
        layouts_dir=getattr(args, "layouts", None),
        ckpt=args.ckpt,
        layout_ckpt=args.layout_ckpt,
        sources=args.sources,
        seed=args.seed,
        use_semantic=not args.no_semantic,
        layout_tta=args.layout_tta,
        strict=args.strict,
        consensus=ConsensusConfig(enabled=not args.no_floor_consensus, tol=args.consensus_tol),
        room_solve=room_solve_from_args(args),
        overwrite=getattr(args, "overwrite", False),
        device=args.device,
    )


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    rec = reconstruct_scene(args.scene_dir, args.out, config_from_args(args), progress=not args.no_progress)
    summary = rec.summary.to_json()  # what summary.json holds (--json prints it)
    import sys

    for line in summary["warnings"]:
        print(f"layoutmvs reconstruct: warning: {line}", file=sys.stderr)
    for f in summary["failed"]:
        print(f"layoutmvs reconstruct: failed: {f['error']}", file=sys.stderr)
    n = len(summary["panoramas"])
    heights = ", ".join(f"{p['id']} {p['camera_height']:.3f}" for p in summary["panoramas"][:6])
    more = f" and {n - 6} more" if n > 6 else ""
    line = (
        f"wrote {n} panorama(s) to {args.out} (method {summary['method']}, "
        f"{summary['timings']['s_per_view']:.3f} s per view)"
        + (f"; {len(summary['failed'])} failed (listed in summary.json)" if summary["failed"] else "")
    )
    emit(args, [line, f"camera heights: {heights}{more}"] if n else [line], summary)
    return 3 if summary["failed"] else 0
