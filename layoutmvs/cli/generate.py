"""``layoutmvs generate``: write synthetic scene folders (rendered rooms with ground truth)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from layoutmvs.cli.options import seed_type

if TYPE_CHECKING:
    from layoutmvs.synthetic.storey import StoreyConfig


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "generate",
        help="render synthetic multi-view scenes into scene folders",
        description="Write N synthetic scene folders DIR/scene_00000 ... (rgb/, semantic/, depth/, "
        "layout_depth/, layout/, scene.json). The same seed gives the same bytes, whatever --workers. "
        "With --storey each folder is one multi-room storey (rooms, walls and openings in scene.json; views "
        "see through doorways and passages).",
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
    p.add_argument(
        "--storey", action="store_true", help="one multi-room storey per scene (presets textured, textureless)"
    )
    p.add_argument("--rooms-min", type=int, default=3, help="--storey: fewest true rooms per storey")
    p.add_argument("--rooms-max", type=int, default=12, help="--storey: most true rooms per storey")
    p.add_argument("--views-per-room-min", type=int, default=1, help="--storey: fewest panoramas per room")
    p.add_argument("--views-per-room-max", type=int, default=4, help="--storey: most panoramas per room")
    p.add_argument("--non-manhattan", type=float, default=0.15, help="--storey: probability of one skewed outer wall")
    p.add_argument("--overwrite", action="store_true", help="replace existing scene folders")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_generate)


def _generate(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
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
    storey = _storey_config(args)
    paths = generate_scenes(
        args.out,
        args.scenes,
        args.seed,
        config,
        workers=args.workers,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        storey=storey,
    )
    print(f"wrote {len(paths)} scene(s) to {args.out}")
    return 0


_STOREY_OPTIONS = ("rooms_min", "rooms_max", "views_per_room_min", "views_per_room_max", "non_manhattan")


def _storey_config(args: argparse.Namespace) -> StoreyConfig | None:
    """The storey settings of ``--storey`` (``None`` without it; its options alone are refused)."""
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.synthetic.storey import StoreyConfig
    from layoutmvs.synthetic.storey_scene import STOREY_PRESETS

    defaults = StoreyConfig()
    if not args.storey:
        given = [k for k in _STOREY_OPTIONS if getattr(args, k) != _default(k, defaults)]
        if given:
            raise ValueError(f"--{given[0].replace('_', '-')} needs --storey")
        return None
    if args.preset not in STOREY_PRESETS:
        raise ValueError(f"--preset {args.preset}: --storey renders the presets {', '.join(STOREY_PRESETS)}")
    if not 1 <= args.rooms_min <= args.rooms_max <= 40:
        raise ValueError(
            f"--rooms-min / --rooms-max: need 1 <= min <= max <= 40, got {args.rooms_min}, {args.rooms_max}"
        )
    vmin, vmax = args.views_per_room_min, args.views_per_room_max
    if not 1 <= vmin <= vmax <= 8:
        raise ValueError(f"--views-per-room-min / --views-per-room-max: need 1 <= min <= max <= 8, got {vmin}, {vmax}")
    if not 0.0 <= args.non_manhattan <= 1.0:
        raise ValueError(f"--non-manhattan: a probability in [0, 1], got {args.non_manhattan}")
    return StoreyConfig(
        rooms_min=args.rooms_min,
        rooms_max=args.rooms_max,
        views_min=vmin,
        views_max=vmax,
        non_manhattan=args.non_manhattan,
    )


def _default(key: str, defaults: StoreyConfig) -> object:
    return {"views_per_room_min": defaults.views_min, "views_per_room_max": defaults.views_max}.get(
        key, getattr(defaults, key, None)
    )
