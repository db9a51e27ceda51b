"""Side by side: another checkout's photometric cost volume against this tree's, in one process (issue 34).

On a loaded machine only an interleaved comparison in one process holds: both versions run alternately on the
same inputs, each timed in CPU seconds (``time.process_time``). ``--old`` is another checkout's ``layoutmvs``
folder (e.g. main's); its ``models`` package is copied to a temporary folder and imported as ``oldm``.

    # views of generated rooms (bench photometric's setup), the medians and the results of both
    PYTHONPATH=$PWD python scripts/photometric_side_by_side.py --old /work/main/layoutmvs views --seeds 300-307
    # a whole tour (run_tour's defaults) with every photometric call made by both; the tour goes on with this tree's
    PYTHONPATH=$PWD python scripts/photometric_side_by_side.py --old /work/main/layoutmvs tour PANOS POSES OUT

Prints one JSON object: CPU and wall seconds of both sides. torch runs on ``--threads`` threads (default 1);
both sides get the same config unless ``--old-chunk`` sets the old side's ``chunk_size``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch


def _load_old(old: Path):
    tmp = Path(tempfile.mkdtemp(prefix="layoutmvs-old-"))
    shutil.copytree(old / "models", tmp / "oldm")
    sys.path.insert(0, str(tmp))
    import oldm.photometric as old_photometric  # noqa: PLC0415  # the copy exists only now

    return old_photometric


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--old", type=Path, required=True, help="the other checkout's layoutmvs folder")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument(
        "--old-chunk", type=int, default=None, help="the old side's chunk_size (default: the same config as the new)"
    )
    sub = p.add_subparsers(dest="what", required=True)
    v = sub.add_parser("views")
    v.add_argument("--seeds", default="0", help="a seed, or a range A-B")
    v.add_argument("--height", type=int, default=512)
    v.add_argument("--sources", type=int, default=3)
    v.add_argument("--preset", default="furnished")
    v.add_argument("--repeats", type=int, default=3, help="calls per view when one seed is given")
    t = sub.add_parser("tour")
    t.add_argument("panos")
    t.add_argument("poses")
    t.add_argument("out")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    old_mod = _load_old(args.old)
    import layoutmvs.methods.photometric as method_module  # noqa: PLC0415  # after the old copy's path

    new_fn = method_module.photometric_element_distances
    rows: list[dict[str, float | bool]] = []

    def both(*a, config=None, **k):
        old_cfg = dataclasses.asdict(config)
        if args.old_chunk is not None:
            old_cfg["chunk_size"] = args.old_chunk
        oc = old_mod.PhotometricConfig(**old_cfg)
        out, cpu, wall = {}, {}, {}
        for name in ("old", "new") if len(rows) % 2 == 0 else ("new", "old"):
            t0, w0 = time.process_time(), time.perf_counter()
            fn = old_mod.photometric_element_distances
            out[name] = fn(*a, config=oc, **k) if name == "old" else new_fn(*a, config=config, **k)
            cpu[name], wall[name] = time.process_time() - t0, time.perf_counter() - w0
        dd = (out["old"]["distance"] - out["new"]["distance"]).nan_to_num(0.0)
        same = bool(torch.equal(out["old"]["measured"], out["new"]["measured"]))
        rows.append(
            {
                "old_cpu": cpu["old"],
                "new_cpu": cpu["new"],
                "old_wall": wall["old"],
                "new_wall": wall["new"],
                "diff": float(dd.abs().max()),
                "same": same,
            }
        )
        return out["new"]

    method_module.photometric_element_distances = both
    result: dict[str, object] = {"what": args.what, "threads": torch.get_num_threads()}
    if args.what == "views":
        from layoutmvs.bench.photometric import synthetic_view  # noqa: PLC0415
        from layoutmvs.methods.registry import make_method  # noqa: PLC0415
        from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene  # noqa: PLC0415

        lo, _, hi = args.seeds.partition("-")
        for seed in range(int(lo), int(hi or lo) + 1):
            cfg = GeneratorConfig(preset=args.preset, height=args.height, views_min=1 + args.sources)
            scene = generate_scene(seed, 0, dataclasses.replace(cfg, views_max=1 + args.sources))
            fn = make_method("photometric", options={}, device="cpu")
            view, _ = synthetic_view(scene, fn.working_height(args.height), args.sources)
            for _ in range(args.repeats if lo == (hi or lo) else 1):
                fn(view)
    else:
        from layoutmvs.pipeline.tour import TourConfig, run_tour  # noqa: PLC0415

        run_tour(args.panos, args.poses, args.out, TourConfig())
    result.update(
        calls=len(rows),
        old_cpu_s_total=round(sum(float(r["old_cpu"]) for r in rows), 3),
        new_cpu_s_total=round(sum(float(r["new_cpu"]) for r in rows), 3),
        ratio_median=round(statistics.median(float(r["old_cpu"]) / float(r["new_cpu"]) for r in rows), 3),
        old_wall_s_median=round(statistics.median(float(r["old_wall"]) for r in rows), 4),
        new_wall_s_median=round(statistics.median(float(r["new_wall"]) for r in rows), 4),
        wall_ratio_median=round(statistics.median(float(r["old_wall"]) / float(r["new_wall"]) for r in rows), 3),
        max_abs_distance_diff_m=max(float(r["diff"]) for r in rows),
        measured_same_in_all=all(bool(r["same"]) for r in rows),
    )
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
