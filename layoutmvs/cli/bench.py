"""``layoutmvs bench ...``: benchmarks that print one JSON object."""

from __future__ import annotations

import argparse
import json

from layoutmvs.cli.options import add_device_option, add_method_options, device_from_args, key_value, seed_type


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    add_device_option(g, "the cost volumes")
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
    add_device_option(i, "the network")
    i.add_argument("--seed", type=seed_type, default=0)
    i.set_defaults(func=_infer)

    ph = bsub.add_parser("photometric", help="training-free photometric method: seconds per view")
    ph.add_argument("--height", type=int, default=512, help="input height H (width 2H)")
    ph.add_argument("--sources", type=int, default=3, help="source views K")
    ph.add_argument("--repeats", type=int, default=5)
    ph.add_argument("--preset", choices=["textured", "textureless", "furnished", "real"], default="furnished")
    ph.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ph.add_argument("--seed", type=seed_type, default=0)
    add_device_option(ph, "the photometric cost volume")
    add_method_options(ph, "-o height=512")
    ph.set_defaults(func=_photometric)

    t = bsub.add_parser(
        "tour", help="a synthetic storey through every step of `layoutmvs tour`: seconds per step, memory, profile"
    )
    t.add_argument("--views", type=int, default=24, help="panoramas wanted (rooms of three)")
    t.add_argument("--height", type=int, default=512, help="panorama height H (width 2H)")
    t.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    t.add_argument("--no-profile", action="store_true", help="skip the cProfile summary (no profiling overhead)")
    t.add_argument("--no-adapt", action="store_true", help="skip the tour's adapt step")
    t.add_argument("--no-report", action="store_true", help="skip the tour's report step")
    t.add_argument("--keep", default=None, metavar="DIR", help="keep the capture and the tour folder in DIR")
    t.add_argument("--seed", type=seed_type, default=0)
    add_device_option(t, "the methods and the layout network")
    t.set_defaults(func=_tour)

    rl = bsub.add_parser(
        "real", help="2D layout quality of a layout checkpoint on the real fixtures (lgtnet_demo, zind_pair_1050)"
    )
    rl.add_argument(
        "--fixtures", default="../shared/fixtures/real", help="the folder holding lgtnet_demo/ and zind_pair_1050/"
    )
    rl.add_argument("--layout-ckpt", default=None, help="a layout checkpoint (default: the shipped layout_sp)")
    rl.add_argument("--tta", action="store_true", help="test-time augmentation (mirror + 3 yaw shifts)")
    rl.add_argument(
        "--reconstruct",
        action="store_true",
        help="also reconstruct zind_pair_1050 (photometric, room solve off and on): camera heights, per-view and "
        "fused 2D IoU against joint_visible_layout",
    )
    rl.add_argument("--seed", type=seed_type, default=0)
    rl.set_defaults(func=_real)
    rs = bsub.add_parser(
        "room-solve",
        help="the room solve on synthetic rooms: wall-offset error, coherency, depth before / after (JSON)",
        description="Generate --rooms synthetic rooms (or read --scenes-dir), estimate every view with each method "
        "and layout source, put them through the floor consensus and score three states against the true rooms: "
        "the 2D layouts at the consensus scale (the prior), the consensus (reconstruct --no-room-solve) and the "
        "room solve; print one JSON object (layoutmvs.bench.room_solve).",
    )
    rs.add_argument("--rooms", type=int, default=12, help="rooms (scenes) to generate or read (default 12)")
    rs.add_argument("--views", type=int, nargs=2, default=(3, 4), metavar=("MIN", "MAX"), help="panoramas per room")
    rs.add_argument("--height", type=int, default=256, help="panorama height H (width 2H; default 256)")
    rs.add_argument("--preset", default="furnished", help="generator preset (default furnished)")
    rs.add_argument("--layouts", nargs="+", choices=["predicted", "true"], default=["predicted", "true"])
    rs.add_argument("--methods", nargs="+", default=["photometric"], help="methods (default photometric)")
    rs.add_argument("--scenes-dir", default=None, help="existing scene folders (e.g. a demo's OUT/scenes)")
    rs.add_argument(
        "--estimates-dir",
        default=None,
        help="keep / reuse the methods' estimates here (one .safetensors file per scene, method and layout source; "
        "reading one runs no code; a file there made for another scene, seed or method, or damaged, is refused: "
        "delete it to recompute)",
    )
    rs.add_argument(
        "--speed-views", type=int, default=0, help="also time the room solve's share on one room of this many views"
    )
    rs.add_argument(
        "-r",
        "--room-solve-option",
        action="append",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="a room solve setting (a RoomSolveConfig field), e.g. -r prior_weight=0.5 (repeatable)",
    )
    rs.add_argument("--seed", type=seed_type, default=100, help="generator and reconstruction seed (default 100)")
    rs.set_defaults(func=_room_solve)

    fu = bsub.add_parser(
        "fuse",
        help="fusion and floor consensus on a synthetic tour of N views: seconds and peak memory (JSON)",
        description="Build a tour of --views views in memory (box rooms side by side, --views-per-room each), "
        "time fuse_records on its records and floor_consensus on its views (no rooms: one storey group), print "
        "one JSON object (layoutmvs.bench.fuse).",
    )
    fu.add_argument("--views", type=int, default=1000, help="views in the tour (default 1000)")
    fu.add_argument("--views-per-room", type=int, default=4, help="views per room (default 4)")
    fu.add_argument("--height", type=int, default=32, help="records' panorama height (width 2H; default 32)")
    fu.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    fu.add_argument("--seed", type=seed_type, default=0)
    fu.set_defaults(func=_fuse)

    a = bsub.add_parser(
        "adapt",
        help="self-training (layoutmvs adapt) on synthetic tours: 2D IoU before / after, tour and held-out",
        description="Generate a tour (--scenes rooms, seed SEED) and a held-out set (--heldout rooms, seed SEED+1) "
        "of one --preset, evaluate the layout checkpoint on both, adapt it on the tour (no labels), evaluate "
        "again; print one JSON object (also the pseudo-labels' latitude error against the truth).",
    )
    a.add_argument("--preset", default="textureless", help="generator preset of both sets (default textureless)")
    a.add_argument("--scenes", type=int, default=6, help="rooms in the tour (default 6)")
    a.add_argument("--heldout", type=int, default=6, help="rooms in the held-out set (default 6; 0 = none)")
    a.add_argument("--height", type=int, default=128, help="panorama and network height (default 128)")
    a.add_argument("--views", type=int, nargs=2, default=(3, 5), metavar=("MIN", "MAX"), help="panoramas per room")
    a.add_argument("--jitter", type=float, default=0.0, help="per-view exposure / white-balance jitter")
    a.add_argument("--steps", type=int, default=300, help="adapt's fine-tuning steps (default 300)")
    a.add_argument("--ckpt", default=None, help="the base layout checkpoint (default: shipped)")
    a.add_argument("--tour-dir", default=None, help="existing scene folders instead of generating the tour")
    a.add_argument("--heldout-dir", default=None, help="existing scene folders instead of generating the held-out set")
    a.add_argument("--work-dir", default=None, help="keep the scenes and the adapted checkpoint here")
    a.add_argument("--no-diagnose", action="store_true", help="skip the pseudo-labels' error against the truth")
    a.add_argument(
        "--zind-pair",
        default=None,
        metavar="DIR",
        help="instead: the real pair zind_pair_1050 (IoU against pair.json's joint_visible_layout, before / after)",
    )
    a.add_argument("--seed", type=seed_type, default=0)
    a.add_argument(
        "-a",
        "--adapt-option",
        action="append",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="an adapt setting, e.g. -a lr=3e-4 -a anchor_weight=0 -a tau=0.03 (repeatable)",
    )
    a.set_defaults(func=_adapt)

    rg = bsub.add_parser(
        "register",
        help="poses from the panoramas alone against the truth: synthetic storeys and the real ZInD pair",
        description="Register each storey of --storeys (layoutmvs generate --storey) and the real pair --real; "
        "print one JSON object (layoutmvs.bench.register).",
    )
    rg.add_argument("--storeys", default=None, metavar="DIR", help="a folder of storeys (generate --storey --out DIR)")
    rg.add_argument(
        "--layouts",
        choices=["true", "network", "line-prior"],
        default="true",
        help="the storeys' 2D layouts: their true layout/ (default), the network's or the line prior's",
    )
    rg.add_argument("--height", type=int, default=128, help="the photometric checks' working height (default 128)")
    rg.add_argument("--real", default=None, metavar="DIR", help="the real pair zind_pair_1050 (skipped when absent)")
    rg.add_argument("--seed", type=seed_type, default=0)
    rg.add_argument("--cross-room", action="store_true", help="register with the cross-room step (register's)")
    rg.add_argument(
        "--no-floor-search", dest="floor_search", action="store_false", help="register without the floor search"
    )
    rg.add_argument("--features", action="store_true", help="register with the feature-match hypotheses (register's)")
    rg.set_defaults(func=_register)


def _geometry(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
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
        device=device_from_args(args),
    )
    print(json.dumps(result, indent=2))
    return 0


def _render(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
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
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.infer import bench_infer

    result = bench_infer(
        height=args.height,
        sources=args.sources,
        hypotheses=args.hypotheses,
        repeats=args.repeats,
        ckpt=args.ckpt,
        threads=args.threads,
        device=device_from_args(args),
        seed=args.seed,
    )
    print(json.dumps(result, indent=2))
    return 0


def _photometric(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.photometric import bench_photometric

    result = bench_photometric(
        height=args.height,
        sources=args.sources,
        repeats=args.repeats,
        seed=args.seed,
        threads=args.threads,
        preset=args.preset,
        options=dict(args.option),
        device=device_from_args(args),
    )
    print(json.dumps(result, indent=2))
    return 0


def _tour(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.tour import bench_tour

    result = bench_tour(
        views=args.views,
        height=args.height,
        seed=args.seed,
        threads=args.threads,
        device=device_from_args(args),
        profile=not args.no_profile,
        adapt=not args.no_adapt,
        report=not args.no_report,
        keep=args.keep,
    )
    print(json.dumps(result, indent=2))
    return 0


def _real(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.real import real_layout_figures

    result = real_layout_figures(
        args.fixtures, ckpt=args.layout_ckpt, tta=args.tta, seed=args.seed, reconstruct=args.reconstruct
    )
    print(json.dumps(result, indent=2))
    return 0


def _room_solve(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.room_solve import bench_room_solve
    from layoutmvs.pipeline.config import RoomSolveConfig

    result = bench_room_solve(
        rooms=args.rooms,
        views=tuple(args.views),
        height=args.height,
        preset=args.preset,
        seed=args.seed,
        layouts=args.layouts,
        methods=args.methods,
        scenes_dir=args.scenes_dir,
        room_solve=RoomSolveConfig(**dict(args.room_solve_option)),
        speed_views=args.speed_views,
        estimates_dir=args.estimates_dir,
    )
    print(json.dumps(result, indent=2))
    return 0


def _adapt(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.adapt import bench_adapt, bench_adapt_zind_pair

    if args.zind_pair is not None:
        result = bench_adapt_zind_pair(
            args.zind_pair,
            steps=args.steps,
            seed=args.seed,
            ckpt=args.ckpt,
            work_dir=args.work_dir,
            adapt_options=dict(args.adapt_option),
        )
        print(json.dumps(result, indent=2))
        return 0
    result = bench_adapt(
        preset=args.preset,
        scenes=args.scenes,
        heldout=args.heldout,
        height=args.height,
        seed=args.seed,
        steps=args.steps,
        ckpt=args.ckpt,
        views=tuple(args.views),
        jitter=args.jitter,
        work_dir=args.work_dir,
        scenes_dir=args.tour_dir,
        heldout_dir=args.heldout_dir,
        diagnose=not args.no_diagnose,
        adapt_options=dict(args.adapt_option),
    )
    print(json.dumps(result, indent=2))
    return 0


def _fuse(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.fuse import bench_fuse

    result = bench_fuse(args.views, args.views_per_room, args.height, args.seed, threads=args.threads)
    print(json.dumps(result, indent=2))
    return 0


def _register(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.bench.register import bench_register

    if args.storeys is None and args.real is None:
        raise ValueError("bench register: give --storeys DIR, --real DIR or both")
    result = bench_register(
        args.storeys,
        args.layouts,
        args.height,
        args.seed,
        real=args.real,
        cross_room=args.cross_room,
        floor_search=args.floor_search,
        features=args.features,
    )
    print(json.dumps(result, indent=2))
    return 0
