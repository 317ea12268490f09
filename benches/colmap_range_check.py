#!/usr/bin/env python3
"""Depth ranges of `awmvs import-colmap` on a real SfM of a synthetic scene, against its GT.

Not part of the build or the tests (it needs pycolmap and numpy, from PyPI, in a venv outside
the repository). It takes a scene written by `awmvs synth` (exact GT depth), runs pycolmap's SfM
on its images (SIFT, exhaustive matching, incremental mapping, undistortion to PINHOLE), imports
the model with each range policy given, maps the GT into the SfM frame (the similarity between
the GT and the SfM camera centres) and prints, per policy and view, the share of GT depths inside
the imported range and the range's width relative to the GT's.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install pycolmap==4.2.1 numpy
    awmvs synth --out /tmp/rc/scene --views 8 --width 640 --height 512 --seed 5
    /tmp/venv/bin/python benches/colmap_range_check.py /tmp/rc/scene /tmp/rc/work \
        --awmvs target/release/awmvs --policy default --policy colmap2mvsnet
"""

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pycolmap

POLICIES = {
    # The import defaults (no config file).
    "default": None,
    # colmap2mvsnet's rule exactly.
    "colmap2mvsnet": 'depth_range_points = "observed"\ndepth_percentiles_pct = [1.0, 99.0]\ndepth_outlier_gap = 0.0\ndepth_margin = 0.0\n',
    # The previous default: observed points, 1st-99th percentile, 5% margin.
    "observed_5pct": 'depth_range_points = "observed"\ndepth_percentiles_pct = [1.0, 99.0]\ndepth_outlier_gap = 0.0\ndepth_margin = 0.05\n',
}


def read_pfm(path):
    with open(path, "rb") as f:
        kind = f.readline().strip()
        assert kind == b"Pf", f"{path}: expected a grey PFM"
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w)).astype(np.float64)


def read_cam(path):
    lines = Path(path).read_text().split("\n")
    ext = np.array([[float(x) for x in lines[1 + r].split()] for r in range(4)])
    depth = [float(x) for x in lines[11].split()]
    return ext, depth


def umeyama(src, dst):
    """s, R, t minimising |dst - (s R src + t)|."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, d, vt = np.linalg.svd(b.T @ a / len(src))
    e = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        e[2, 2] = -1
    r = u @ e @ vt
    s = np.trace(np.diag(d) @ e) / a.var(0).sum()
    return s, r, mu_d - s * r @ mu_s


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene", type=Path, help="scene folder written by `awmvs synth`")
    ap.add_argument("work", type=Path, help="working folder (SfM, imports)")
    ap.add_argument("--awmvs", default="awmvs", help="the awmvs binary")
    ap.add_argument("--policy", action="append", choices=sorted(POLICIES), default=None)
    ap.add_argument("--gt-frame-scenes", type=Path, default=None,
                    help="also write, per policy, a copy of the GT scene whose depth ranges are "
                         "the imported ones mapped back to GT units (DIR/<policy>), to predict "
                         "on and compare with the GT ranges")
    args = ap.parse_args()
    policies = args.policy or ["default", "colmap2mvsnet"]
    work = args.work
    photos = work / "photos"
    dense = work / "dense"
    if not (dense / "sparse").is_dir():
        shutil.rmtree(work, ignore_errors=True)
        photos.mkdir(parents=True)
        for p in sorted((args.scene / "images").iterdir()):
            shutil.copy(p, photos / p.name)
        db = work / "database.db"
        pycolmap.extract_features(db, photos)
        pycolmap.match_exhaustive(db)
        recs = pycolmap.incremental_mapping(db, photos, work / "sparse")
        best = max(recs, key=lambda k: recs[k].num_reg_images())
        print(f"SfM: {recs[best].num_reg_images()} images, {recs[best].num_points3D()} points")
        pycolmap.undistort_images(dense, work / "sparse" / str(best), photos, output_type="COLMAP")
    rec = pycolmap.Reconstruction(dense / "sparse")
    names = {img.name: img for img in rec.images.values()}

    print(f"{'policy':>14} {'view':>4} {'GT inside':>9} {'range/GT':>8}  range (SfM units)")
    for policy in policies:
        out = work / f"imported_{policy}"
        cmd = [args.awmvs, "-q", "import-colmap", str(dense / "sparse"), str(dense / "images"),
               "--out", str(out), "--overwrite"]
        if POLICIES[policy] is not None:
            cfg = work / f"{policy}.toml"
            cfg.write_text(POLICIES[policy])
            cmd += ["--config", str(cfg)]
        subprocess.run(cmd, check=True)
        # View ids follow the sorted names; image_names.txt maps them back.
        rows = [l.split(" ", 2) for l in (out / "image_names.txt").read_text().splitlines()
                if not l.startswith("#")]
        gt_c, sfm_c, views = [], [], []
        for vid, _, name in rows:
            gt_id = int(Path(name).stem)
            ext, _ = read_cam(args.scene / "cams" / f"{gt_id:08d}_cam.txt")
            r, t = ext[:3, :3], ext[:3, 3]
            gt_c.append(-r.T @ t)
            img = names[name]
            pose = img.cam_from_world()
            rs, ts = pose.rotation.matrix(), pose.translation
            sfm_c.append(-rs.T @ ts)
            views.append((int(vid), gt_id))
        s, _, _ = umeyama(np.array(gt_c), np.array(sfm_c))
        worst = 1.0
        for vid, gt_id in views:
            gt = read_pfm(args.scene / "depths" / f"{gt_id:08d}.pfm")
            d = s * gt[np.isfinite(gt) & (gt > 0)]
            _, line = read_cam(out / "cams" / f"{vid:08d}_cam.txt")
            lo, hi = line[0], line[3]
            inside = np.mean((d >= lo) & (d <= hi))
            worst = min(worst, inside)
            width = (hi - lo) / (d.max() - d.min())
            print(f"{policy:>14} {vid:>4} {inside:>9.4f} {width:>8.2f}  {lo:.4f} .. {hi:.4f}"
                  f"  (GT {d.min():.4f} .. {d.max():.4f})")
        print(f"{policy:>14} worst view: {worst:.4f} of its GT depths inside the range")
        if args.gt_frame_scenes is not None:
            dst = args.gt_frame_scenes / policy
            shutil.rmtree(dst, ignore_errors=True)
            shutil.copytree(args.scene, dst)
            for vid, gt_id in views:
                _, line = read_cam(out / "cams" / f"{vid:08d}_cam.txt")
                lo, hi, num = line[0] / s, line[3] / s, int(line[2])
                path = dst / "cams" / f"{gt_id:08d}_cam.txt"
                lines = path.read_text().split("\n")
                lines[11] = f"{float(lo)!r} {float((hi - lo) / (num - 1))!r} {num} {float(hi)!r}"
                path.write_text("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
