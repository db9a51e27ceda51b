"""``layoutmvs generate``: write synthetic scene folders (rendered rooms with ground truth)."""

from __future__ import annotations

import argparse

from layoutmvs.cli.options import seed_type


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "generate",
        help="render synthetic multi-view scenes into scene folders",
        description="Write N synthetic scene folders DIR/scene_00000 ... (rgb/, semantic/, depth/, "
        "layout_depth/, layout/, scene.json). The same seed gives the same bytes, whatever --workers.",
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--scenes", type=int, required=True, help="number of scenes N (>= 1)")
    p.add_argument("--seed", type=seed_type, default=0)
    p.add_argument("--preset", choices=["textured", "textureless", "furnished", "real", "mixed"], default="textured")
    p.add_argument("--height", type=int, default=256, help="panorama height H, even (width 2H)")
    p.add_argument("--views-min", type=int, default=2)
    p.add_argument("--views-max", type=int, default=6)
    p.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    p.add_argument("--supersample", type=int, default=2, help="RGB supersampling factor s (s x s per pixel)")
    p.add_argument("--per-view-height", action="store_true", help="a camera height per view (default: per scene)")
    p.add_argument("--jitter", type=float, default=0.0, help="per-view exposure/white-balance jitter (0 = off)")
    p.add_argument("--overwrite", action="store_true", help="replace existing scene folders")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_generate)


def _generate(args: argparse.Namespace) -> int:
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scenes

    if args.scenes < 1:
        raise ValueError(f"--scenes must be >= 1, got {args.scenes}")
    if args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    config = GeneratorConfig(
        preset=args.preset,
        height=args.height,
        views_min=args.views_min,
        views_max=args.views_max,
        supersample=args.supersample,
        per_view_height=args.per_view_height,
        jitter=args.jitter,
    )
    config.validate()  # height, views, supersample, jitter: errors name the setting
    paths = generate_scenes(
        args.out,
        args.scenes,
        args.seed,
        config,
        workers=args.workers,
        overwrite=args.overwrite,
        progress=not args.no_progress,
    )
    print(f"wrote {len(paths)} scene(s) to {args.out}")
    return 0
