#!/usr/bin/env python3
"""Write the real photographs bundled with scikit-image as texture folders for awmvs-synth.

`scene.textures.photo_prob` lays photos from `scene.textures.photo_dir` on synthetic surfaces
(docs/synth.md). This script fills two folders from scikit-image 0.26.0's bundled data, offline
and deterministic:

    python3 -m venv /tmp/venv-sk && /tmp/venv-sk/bin/pip install scikit-image==0.26.0
    /tmp/venv-sk/bin/python tools/photo_textures.py OUT_DIR

- OUT_DIR/train: photos for training scenes;
- OUT_DIR/heldout: other photos, for held-out test scenes only.

The Middlebury "Motorcycle" pair is never written: it is the real-photo test (tools/
motorcycle_scene.py). Mostly black or synthetic images (the Hubble field, the retina, the
colour wheel, text, logos, silhouettes) are left out. The photos are copied unchanged as PNG.
"""

import argparse
import os

import numpy as np
import skimage
import skimage.data
import skimage.io

TRAIN = ["astronaut", "brick", "chelsea", "coffee", "grass", "immunohistochemistry", "page", "rocket"]
HELDOUT = ["camera", "coins", "gravel", "moon"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", help="output folder (train/ and heldout/ are made inside)")
    args = ap.parse_args()
    if skimage.__version__ != "0.26.0":
        print(f"warning: scikit-image {skimage.__version__}, the folders were defined with 0.26.0")
    for split, names in [("train", TRAIN), ("heldout", HELDOUT)]:
        folder = os.path.join(args.out, split)
        os.makedirs(folder, exist_ok=True)
        for name in names:
            img = np.asarray(getattr(skimage.data, name)())
            if img.dtype != np.uint8:
                raise SystemExit(f"{name}: expected 8-bit pixels, got {img.dtype}")
            path = os.path.join(folder, f"{name}.png")
            tmp = path + ".tmp.png"
            skimage.io.imsave(tmp, img, check_contrast=False)
            os.replace(tmp, path)
            print(f"{path}: {img.shape[1]}x{img.shape[0]}{'' if img.ndim == 3 else ' grey'}")


if __name__ == "__main__":
    main()
