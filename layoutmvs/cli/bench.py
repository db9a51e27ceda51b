"""``layoutmvs bench ...``: benchmarks that print one JSON object."""

from __future__ import annotations

import argparse
import json

from layoutmvs.cli.options import add_method_options, seed_type


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks (print JSON)")
    bsub = p.add_subparsers(dest="bench", metavar="WHAT")
    bsub.required = True

    g = bsub.add_parser("geometry", help="layout homography vs sphere sweep volume: time and peak memory")
    g.add_argument("--batch", type=int, default=1)
    g.add_argument("--views", type=int, default=3, help="source views K")
    g.add_argument("--channels", type=int, default=32)
    g.add_argument("--height", type=int, default=128, help="reference/source height H (width 2H)")
    g.add_argument("--depths", type=int, default=64, help="hypotheses D")
    g.add_argument("--repeats", type=int, default=7)
    g.add_argument("--chunk", type=int, default=None, help="hypotheses per chunk (default: all)")
    g.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    g.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocesses")
    g.add_argument("--seed", type=seed_type, default=0)
    g.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    g.set_defaults(func=_geometry)

    r = bsub.add_parser("render", help="synthetic renderer throughput (panoramas/s, every output map)")
    r.add_argument("--height", type=int, default=256, help="panorama height H (width 2H)")
    r.add_argument("--supersample", type=int, default=2, help="RGB supersampling factor")
    r.add_argument("--rooms", type=int, default=4)
    r.add_argument("--views", type=int, default=3, help="views per room")
    r.add_argument("--repeats", type=int, default=5)
    r.add_argument(
        "--preset",
        choices=["textured", "textureless", "furnished", "real", "all"],
        default="furnished",
        help="scene preset ('all': each preset in turn, one JSON)",
    )
    r.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    r.add_argument("--seed", type=seed_type, default=0)
    r.set_defaults(func=_render)

    i = bsub.add_parser("infer", help="learned layout MVS: seconds per view (the whole learned method)")
    i.add_argument("--height", type=int, default=256, help="input height H (width 2H), a multiple of 32")
    i.add_argument("--sources", type=int, default=3, help="source views K")
    i.add_argument("--hypotheses", type=int, default=48, help="hypotheses D (ignored with --ckpt)")
    i.add_argument("--repeats", type=int, default=5)
    i.add_argument("--ckpt", default=None, help="an exported checkpoint (default: conf/model/mvlayout.yaml)")
    i.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    i.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    i.add_argument("--seed", type=seed_type, default=0)
    i.set_defaults(func=_infer)

    ph = bsub.add_parser("photometric", help="training-free photometric method: seconds per view")
    ph.add_argument("--height", type=int, default=512, help="input height H (width 2H)")
    ph.add_argument("--sources", type=int, default=3, help="source views K")
    ph.add_argument("--repeats", type=int, default=5)
    ph.add_argument("--preset", choices=["textured", "textureless", "furnished", "real"], default="furnished")
    ph.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ph.add_argument("--seed", type=seed_type, default=0)
    add_method_options(ph, "-o height=512")
    ph.set_defaults(func=_photometric)

    rl = bsub.add_parser(
        "real", help="2D layout quality of a layout checkpoint on the real fixtures (lgtnet_demo, zind_pair_1050)"
    )
    rl.add_argument(
        "--fixtures", default="../shared/fixtures/real", help="the folder holding lgtnet_demo/ and zind_pair_1050/"
    )
    rl.add_argument("--layout-ckpt", default=None, help="a layout checkpoint (default: the shipped layout_sp)")
    rl.add_argument("--tta", action="store_true", help="test-time augmentation (mirror + 3 yaw shifts)")
    rl.add_argument("--seed", type=seed_type, default=0)
    rl.set_defaults(func=_real)


def _geometry(args: argparse.Namespace) -> int:
    from layoutmvs.bench.geometry import bench_geometry

    result = bench_geometry(
        batch=args.batch,
        views=args.views,
        channels=args.channels,
        height=args.height,
        depths=args.depths,
        repeats=args.repeats,
        chunk_size=args.chunk,
        threads=args.threads,
        memory=not args.no_memory,
        seed=args.seed,
        device=args.device,
    )
    print(json.dumps(result, indent=2))
    return 0


def _render(args: argparse.Namespace) -> int:
    from layoutmvs.bench.render import bench_render

    result = bench_render(
        height=args.height,
        supersample=args.supersample,
        rooms=args.rooms,
        views=args.views,
        repeats=args.repeats,
        preset=args.preset,
        threads=args.threads,
        seed=args.seed,
    )
    print(json.dumps(result, indent=2))
    return 0


def _infer(args: argparse.Namespace) -> int:
    from layoutmvs.bench.infer import bench_infer

    result = bench_infer(
        height=args.height,
        sources=args.sources,
        hypotheses=args.hypotheses,
        repeats=args.repeats,
        ckpt=args.ckpt,
        threads=args.threads,
        device=args.device,
        seed=args.seed,
    )
    print(json.dumps(result, indent=2))
    return 0


def _photometric(args: argparse.Namespace) -> int:
    from layoutmvs.bench.photometric import bench_photometric

    result = bench_photometric(
        height=args.height,
        sources=args.sources,
        repeats=args.repeats,
        seed=args.seed,
        threads=args.threads,
        preset=args.preset,
        options=dict(args.option),
    )
    print(json.dumps(result, indent=2))
    return 0


def _real(args: argparse.Namespace) -> int:
    from layoutmvs.bench.real import real_layout_figures

    result = real_layout_figures(args.fixtures, ckpt=args.layout_ckpt, tta=args.tta, seed=args.seed)
    print(json.dumps(result, indent=2))
    return 0
