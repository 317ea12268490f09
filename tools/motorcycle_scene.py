#!/usr/bin/env python3
"""Turn the Middlebury 2014 "Motorcycle" pair shipped in scikit-image into an MVSNet scene.

A real-photo test for awmvs (issue 14): two rectified views with ground-truth disparity. It is
never used for training. Offline and deterministic: everything comes from scikit-image 0.26.0's
bundled data (`skimage.data.stereo_motorcycle()`, 741x500, the benchmark images downsampled 4x).

    python3 -m venv /tmp/venv-sk && /tmp/venv-sk/bin/pip install scikit-image==0.26.0
    /tmp/venv-sk/bin/python tools/motorcycle_scene.py OUT_DIR [--depth-num 96]

Writes OUT_DIR/images/0000000{0,1}.png, cams/*_cam.txt, pair.txt,
depths/0000000{0,1}.pfm (GT z-depth
in mm, 0 = no GT: the right view's map is all 0) and motorcycle.json (calibration, range, 1%-of-range in mm).

Geometry (the calibration in the docstring of `stereo_motorcycle`, valid for the 741x500 images):
view 0 is the left camera, `[I | 0]`; view 1 the right one, `[I | (-B, 0, 0)]` (centre at
x = +B). Both have f = 994.978 px, cy = 254.877; cx = 311.193 on the left and cx + doffs on the
right (doffs = 31.086). GT z-depth = f·B / (d + doffs) with B = 193.001 mm. The right view has
no GT disparity in scikit-image, so only view 0 is scored.

The depth range in the cam files is the GT's [min, max] widened by 3% on each side (as
`awmvs synth` does), so the test measures depth estimation, not range estimation.
"""

import argparse
import json
import os
import struct

import numpy as np
import skimage
import skimage.data
import skimage.io

F_PX = 994.978
CX_PX = 311.193
CY_PX = 254.877
DOFFS_PX = 31.086
BASELINE_MM = 193.001
MARGIN = 0.03


def write_pfm(path, depth):
    """Single-channel little-endian PFM, rows bottom to top."""
    h, w = depth.shape
    with open(path + ".tmp", "wb") as f:
        f.write(b"Pf\n%d %d\n-1\n" % (w, h))
        f.write(np.ascontiguousarray(depth[::-1], dtype="<f4").tobytes())
    os.replace(path + ".tmp", path)


def write_cam(path, t, cx, depth_min, depth_max, depth_num):
    interval = (depth_max - depth_min) / (depth_num - 1)
    lines = ["extrinsic"]
    for r in range(3):
        row = [1.0 if c == r else 0.0 for c in range(3)] + [t[r]]
        lines.append(" ".join(f"{v:.9g}" for v in row))
    lines += ["0 0 0 1", "", "intrinsic"]
    lines += [f"{F_PX} 0 {cx}", f"0 {F_PX} {CY_PX}", "0 0 1", ""]
    lines.append(f"{depth_min:.9g} {interval:.9g} {depth_num} {depth_max:.9g}")
    with open(path + ".tmp", "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(path + ".tmp", path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="scene folder to write")
    ap.add_argument("--depth-num", type=int, default=96, help="DEPTH_NUM of the cam files")
    args = ap.parse_args()
    if skimage.__version__ != "0.26.0":
        print(f"warning: scikit-image {skimage.__version__}; the reference numbers used 0.26.0")
    left, right, disp = skimage.data.stereo_motorcycle()
    valid = np.isfinite(disp) & (disp + DOFFS_PX > 0)
    depth = np.zeros(disp.shape, np.float32)
    depth[valid] = F_PX * BASELINE_MM / (disp[valid] + DOFFS_PX)
    zmin, zmax = float(depth[valid].min()), float(depth[valid].max())
    dmin, dmax = zmin * (1 - MARGIN), zmax * (1 + MARGIN)
    for sub in ("images", "cams", "depths"):
        os.makedirs(os.path.join(args.out, sub), exist_ok=True)
    skimage.io.imsave(os.path.join(args.out, "images", "00000000.png"), left, check_contrast=False)
    skimage.io.imsave(os.path.join(args.out, "images", "00000001.png"), right, check_contrast=False)
    write_cam(os.path.join(args.out, "cams", "00000000_cam.txt"), (0.0, 0.0, 0.0), CX_PX,
              dmin, dmax, args.depth_num)
    write_cam(os.path.join(args.out, "cams", "00000001_cam.txt"), (-BASELINE_MM, 0.0, 0.0),
              CX_PX + DOFFS_PX, dmin, dmax, args.depth_num)
    write_pfm(os.path.join(args.out, "depths", "00000000.pfm"), depth)
    # No GT for the right view: an all-zero map (every pixel a hole), so it is never scored.
    write_pfm(os.path.join(args.out, "depths", "00000001.pfm"), np.zeros_like(depth))
    with open(os.path.join(args.out, "pair.txt"), "w") as f:
        f.write("2\n0\n1 1 1.0\n1\n1 0 1.0\n")
    info = {
        "source": "skimage.data.stereo_motorcycle (Middlebury 2014 Motorcycle, 4x downsampled)",
        "skimage_version": skimage.__version__,
        "size": [int(left.shape[1]), int(left.shape[0])],
        "f_px": F_PX, "cx_px": CX_PX, "cy_px": CY_PX, "doffs_px": DOFFS_PX,
        "baseline_mm": BASELINE_MM,
        "gt_valid_fraction": float(valid.mean()),
        "gt_depth_mm": [zmin, zmax],
        "depth_range_mm": [dmin, dmax],
        "one_percent_of_range_mm": 0.01 * (dmax - dmin),
    }
    with open(os.path.join(args.out, "motorcycle.json"), "w") as f:
        json.dump(info, f, indent=2)
    print(json.dumps(info))


if __name__ == "__main__":
    main()
