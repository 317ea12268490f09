"""Golden data for the Rust crate `awmvs-net` (docs/network.md), from the PyTorch reference in
`tests/golden/awmvs_ref.py`.

Command (from the repository root; CPU only, deterministic):

    /work/venv-torch/bin/python tests/golden/make_golden.py            # writes tests/golden/data/
    /work/venv-torch/bin/python tests/golden/make_golden.py --pth DIR  # also DIR/checkpoint.pth

Generated with PyTorch 2.15.0 (CPU), safetensors, numpy; `torch.use_deterministic_algorithms(True)`,
one thread. Re-running it rewrites identical files (`--check` regenerates into a temp dir and
compares).

Files (all safetensors; float32 unless noted):

* `state_dict.safetensors`: the full model's state dict, D²HC-RMVSNet key names (200,659 params).
  Every piece below uses these same weights; each piece file also carries its own subset under
  the same keys.
* `warp.safetensors`: cases `a` (mild baseline, part of the grid outside the source image) and
  `b` (source camera turned ~60°: part of the plane is behind it, p_z <= 1e-6, and reads 0).
  Per case: `<c>.src` [1,C,H,W], `<c>.{K,R}_{ref,src}` [1,3,3] f64, `<c>.t_{ref,src}` [1,3] f64,
  `<c>.depths` [N] f64 (exact in f32), `<c>.u`, `<c>.v` [N,1,H,W] f64 (source pixel coordinates,
  unclamped; -10 where invalid), `<c>.valid` [N,1,H,W] u8, `<c>.warped` [N,1,C,H,W].
* `gate.safetensors`: `input` sq [2,32,12,20] -> `output` [2,1,12,20]; weights `gatenet.*`.
* `convlstm_cell.safetensors`: cells 0 (32->16) and 4 (32->8) of the U, one step with nonzero
  state: `cell{0,4}.{x,h,c}` -> `cell{0,4}.{h_next,c_next}`.
* `hu_lstm_step.safetensors`: two consecutive steps of the 5-cell U from zero state (B=2, 12x20):
  `x1`, `x2` [2,32,12,20]; `step{1,2}.logit` [2,1,12,20], `step{1,2}.h{0..4}`, `step{1,2}.c{0..4}`.
* `drenet.safetensors`: `input` [2,3,20,28] standardised -> `output` [2,32,20,28].
* `offset_head.safetensors`: `states` [2,8,6,12,20] -> `raw` [2,6,12,20], `u_symmetric_half`,
  `u_zero_to_one`; also `depth_values` [2,6] (row 0 uniform, row 1 inverse depth reversed) and
  their `spacing` [2,6].
* `cost.safetensors`: V=3: `ref` [2,32,12,20], `warped` [2,2,32,12,20] (sources), `gate_weights`
  [2,2,1,12,20], `gated` [2,32,12,20], `variance` [2,32,12,20].
* `full_forward.safetensors`: B=1, V=3, H=32, W=40, D=8. `images` [1,3,3,32,40] (standardised),
  `K`, `R` [1,3,3,3] f64, `t` [1,3,3] f64; run `uniform` (uniform, near to far) and run
  `inverse_reversed` (inverse depth, far to near): `<run>.depth_values` [1,8], `<run>.logits`,
  `<run>.prob`, `<run>.offset_raw`, `<run>.offset_units` (symmetric_half) [1,8,32,40],
  `<run>.depth`, `<run>.depth_zero_to_one`, `<run>.confidence`, `<run>.expectation`,
  `<run>.top2_gap` (logit gap between the best two slices; pixels with a tiny gap may flip argmax
  under f32 rounding) [1,32,40]. Weights: NOT repeated here (it would push the file over 1 MB);
  they are `state_dict.safetensors`, tied by `state_dict_abs_sum` (f64 sum of |w| over all keys).

Precision: weights and inputs are float32 values. The golden *outputs* are computed with the
model cast to float64 (`model.double()`) and rounded to float32 at the end, so they are the exact
network on those float32 weights/inputs and the whole 1e-4 tolerance is left to the Rust float32
side. The float32 PyTorch run is also done and its deviation from the float64 golden is printed
(it shows what pure f32 rounding costs). Warping geometry (cameras, projected coordinates) is
float64 throughout: cameras are geometry, not network tensors, and awmvs-core keeps them in f64.

Weights: conv weights N(0, (g / sqrt(fan_in))^2), biases N(0, 0.1^2), GroupNorm gamma U(0.7, 1.3)
and beta N(0, 0.1^2), with per-layer gains `g` chosen so that LSTM gate pre-activations and the
offset head's raw output have std ~ 0.7-1 (non-linear, not saturated) on the full-forward input
while float32 rounding stays >10x below the Rust tolerance (see GAINS); the script prints the
std of the intermediate activations and the fraction with |x| > 3.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
import awmvs_ref as ref  # noqa: E402

DATA = Path(__file__).resolve().parent / "data"
SEED = 20240607

# Gains for conv weights, by key prefix (first match wins), chosen from the printed stats: gate
# pre-activations of std ~0.7 (non-linear, not saturated) while pure float32 rounding stays far
# below the Rust tolerance. The recurrence amplifies rounding in the cost (mostly the float32
# sampling grid) about tenfold over 8 slices; with cells at std ~1.2 and logits at std 1.3,
# PyTorch's own float32 run drifted to 3.3e-5 from the float64 golden (Rust: 9.3e-5, too close to
# 1e-4); with these gains it is 5.8e-6.
GAINS = [
    ("feature.conv.", 1.0),
    ("gatenet.2.", 2.0),
    ("cost_regularization.cell_list.0.", 1.0),
    ("cost_regularization.cell_list.1.", 2.5),
    ("cost_regularization.cell_list.2.", 2.5),
    ("cost_regularization.cell_list.", 2.0),
    ("cost_regularization.conv_0.", 3.0),
    ("offset_head.conv0.", 2.0),
    ("offset_head.conv1.", 3.0),
    ("", 1.0),
]


def gain_for(key: str) -> float:
    for prefix, g in GAINS:
        if key.startswith(prefix):
            return g
    return 1.0


def init_weights(model: nn.Module, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    mods = dict(model.named_modules())
    with torch.no_grad():
        for key, p in model.named_parameters():
            mod_name, pname = key.rsplit(".", 1)
            mod = mods[mod_name]
            if isinstance(mod, nn.GroupNorm):
                if pname == "weight":
                    p.copy_(0.7 + 0.6 * torch.rand(p.shape, generator=gen))
                else:
                    p.copy_(0.1 * torch.randn(p.shape, generator=gen))
            elif pname == "bias":
                p.copy_(0.1 * torch.randn(p.shape, generator=gen))
            else:
                if isinstance(mod, nn.ConvTranspose2d):
                    fan_in = p.shape[0] * p[0, 0].numel() / 4  # stride 2: ~1/4 of taps hit each output
                else:
                    fan_in = p[0].numel()
                p.copy_(torch.randn(p.shape, generator=gen) * gain_for(key) / math.sqrt(fan_in))


# ------------------------------------------------------------------------------------------------
# Cameras and a consistent synthetic scene
# ------------------------------------------------------------------------------------------------
def rot(axis, deg):
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    a = math.radians(deg)
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * kx + (1 - math.cos(a)) * kx @ kx


def intr(fx, fy, cx, cy):
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])


def cam_pose(r, center):
    """World-to-camera (R, t) for a camera at `center` with rotation R (rows = camera axes)."""
    return r, -r @ np.asarray(center, dtype=np.float64)


def t64(x):
    return torch.as_tensor(np.asarray(x), dtype=torch.float64)


def rng_images(gen, v, h, w):
    """Smooth random textures plus fine noise, in [0, 255] (then standardised)."""
    base = torch.randn(v, 3, h // 4, w // 4, generator=gen)
    img = F.interpolate(base, size=(h, w), mode="bilinear", align_corners=False)
    img = img + 0.3 * torch.randn(v, 3, h, w, generator=gen)
    return (128 + 50 * img).clamp(0, 255)


# ------------------------------------------------------------------------------------------------
# Activation statistics
# ------------------------------------------------------------------------------------------------
class Stats:
    def __init__(self):
        self.acc: dict[str, list[torch.Tensor]] = {}

    def add(self, name, x):
        self.acc.setdefault(name, []).append(x.detach().double().flatten())

    def report(self):
        print(f"{'activation':<44} {'mean':>9} {'std':>9} {'|x|>3':>7}")
        for k, xs in self.acc.items():
            x = torch.cat(xs)
            print(f"{k:<44} {x.mean().item():9.4f} {x.std().item():9.4f} {(x.abs() > 3).double().mean().item():7.3f}")


def instrumented_forward(model, imgs, cams, depths, stats: Stats):
    """forward_train with hooks recording the interesting activations (float64 model)."""
    hooks = []
    cell_names = {id(c): i for i, c in enumerate(model.cost_regularization.cell_list)}

    def cell_hook(mod, inp, out):
        i = cell_names[id(mod)]
        x, (h, c) = inp
        z = mod.conv(torch.cat([x, h], 1))
        zi, zf, zo, zg = torch.split(z, mod.hidden_dim, 1)
        for n, t in (("i", zi), ("f", zf), ("o", zo), ("g", zg)):
            stats.add(f"cell{i} pre-activation {n}", t)
        stats.add(f"cell{i} h", out[0])
        stats.add(f"cell{i} c", out[1])

    for c in model.cost_regularization.cell_list:
        hooks.append(c.register_forward_hook(cell_hook))
    hooks.append(model.feature.register_forward_hook(lambda m, i, o: stats.add("DRENet features", o)))
    hooks.append(model.gatenet[2].register_forward_hook(lambda m, i, o: stats.add("gate pre-sigmoid", o)))
    hooks.append(model.gatenet.register_forward_hook(lambda m, i, o: stats.add("gate weight w", o)))
    hooks.append(model.gatenet.register_forward_hook(lambda m, i, o: stats.add("sq = (warped - ref)^2", i[0])))
    hooks.append(model.cost_regularization.conv_0.register_forward_hook(lambda m, i, o: stats.add("logit", o)))
    hooks.append(model.offset_head.conv0.register_forward_hook(lambda m, i, o: stats.add("offset conv0 (pre-ReLU)", o)))
    hooks.append(model.offset_head.conv1.register_forward_hook(lambda m, i, o: stats.add("offset raw", o)))
    out = model.forward_train(imgs, cams, depths)
    for hk in hooks:
        hk.remove()
    stats.add("prob", out["prob"])
    stats.add("offset units (symmetric_half)", out["offset_units"])
    return out


def source_depth(cam_r, cam_s, d, h, w):
    """p_z of every reference pixel at plane depth d (float64, numpy), to keep it off the threshold."""
    (kr, rr, tr), (ks, rs, ts) = [[x[0].numpy() for x in c] for c in (cam_r, cam_s)]
    r_rel = rs @ rr.T
    t_rel = ts - r_rel @ tr
    ys, xs = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    pix = np.stack([xs.ravel(), ys.ravel(), np.ones(h * w)])
    p = ks @ (r_rel @ np.linalg.inv(kr) @ pix * d + t_rel[:, None])
    return torch.from_numpy(p[2])


# ------------------------------------------------------------------------------------------------
def prefixed(sd, prefix):
    return {k: v for k, v in sd.items() if k.startswith(prefix)}


def f32(x):
    return x.detach().to(torch.float32).contiguous()


def save(name, tensors: dict):
    path = DATA / name
    clean = {k: v.detach().clone().contiguous() for k, v in tensors.items()}
    # One metadata entry only: safetensors writes the metadata map in hash order.
    save_file(clean, str(path), metadata={"generator": f"tests/golden/make_golden.py, torch {torch.__version__}"})
    size = path.stat().st_size
    assert size < 1_000_000, f"{name} is {size} bytes"
    print(f"wrote {path.relative_to(DATA.parent.parent.parent)}  {size} bytes")
    return size


def max_rel(a, b):
    a = a.double()
    b = b.double()
    return ((a - b).abs() / b.abs().clamp(min=1.0)).max().item()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pth", help="also write DIR/checkpoint.pth (D²HC layout: {'epoch', 'model'})")
    ap.add_argument("--check", action="store_true", help="regenerate into a temp dir and compare bytes")
    ap.add_argument("--out", help="write into this directory instead of tests/golden/data")
    args = ap.parse_args()

    global DATA
    if args.out:
        DATA = Path(args.out)
    if args.check:
        committed = DATA
        DATA = Path(tempfile.mkdtemp(prefix="golden-"))
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(SEED)
    DATA.mkdir(parents=True, exist_ok=True)

    model = ref.AwmvsNet()
    n_backbone = ref.count_params(model) - ref.count_params(model.offset_head)
    assert n_backbone == 198_706, n_backbone
    assert ref.count_params(model.offset_head) == 1_953
    init_weights(model, SEED)
    model.eval()
    sd = {k: f32(v) for k, v in model.state_dict().items()}
    m64 = ref.AwmvsNet().double()
    m64.load_state_dict({k: v.double() for k, v in sd.items()})
    m64.eval()
    gen = torch.Generator().manual_seed(SEED + 1)
    total = 0
    total += save("state_dict.safetensors", sd)

    # -------------------------------------------------------------------- full forward
    B, V, H, W, D = 1, 3, 32, 40, 8
    k = intr(40.0, 41.0, 19.5, 15.5)
    z_plane = 5.7
    ref_r, ref_t = cam_pose(np.eye(3), [0, 0, 0])
    src_poses = [cam_pose(rot([0, 1, 0.2], -4.0), [0.45, 0.05, 0.1]), cam_pose(rot([0.3, 1, 0], 5.0), [-0.5, -0.1, -0.05])]
    Ks = t64(np.stack([k, k, k]))[None]
    Rs = t64(np.stack([ref_r] + [p[0] for p in src_poses]))[None]
    ts = t64(np.stack([ref_t] + [p[1] for p in src_poses]))[None]
    cams = (Ks, Rs, ts)
    # Source images: the reference texture seen through the plane z = z_plane (plus own noise),
    # so the cost has structure; then all views standardised.
    raw_imgs = rng_images(gen, V, H, W).double()
    ref_img = raw_imgs[0:1]
    views = [ref_img[0]]
    for i in range(1, V):
        # source pixel -> reference pixel at the plane: warp the reference into the source view
        u, v_, valid = ref.project_grid(Ks[:, i], Rs[:, i], ts[:, i], Ks[:, 0], Rs[:, 0], ts[:, 0],
                                        torch.tensor([z_plane], dtype=torch.float64) * 1.0, H, W)
        # project_grid maps plane z=depth of the *first* camera; for the source camera the plane is
        # not fronto-parallel, so this is only approximately the same plane: fine for test data.
        wimg = ref.sample_pixels(ref_img, u, v_, valid)[0]
        views.append(0.8 * wimg + 0.2 * raw_imgs[i])
    imgs = ref.standardise(torch.stack(views)[None]).to(torch.float32)
    runs = {
        "uniform": torch.tensor([[4.0 + 0.5 * i for i in range(D)]], dtype=torch.float32),
        "inverse_reversed": torch.tensor(
            [list(reversed([1.0 / (1 / 4.0 + a / (D - 1) * (1 / 7.5 - 1 / 4.0)) for a in range(D)]))], dtype=torch.float32
        ),
    }
    runs["inverse_reversed"][0, 0] = 7.5
    runs["inverse_reversed"][0, -1] = 4.0
    ff = {"images": imgs, "K": Ks, "R": Rs, "t": ts,
          "state_dict_abs_sum": torch.tensor([sum(v.double().abs().sum().item() for v in sd.values())], dtype=torch.float64)}
    stats = Stats()
    print("\nfull forward: B=1 V=3 32x40 D=8")
    for name, dv in runs.items():
        with torch.no_grad():
            o64 = instrumented_forward(m64, imgs.double(), cams, dv.double(), stats) if name == "uniform" else \
                m64.forward_train(imgs.double(), cams, dv.double())
            o32 = model.forward_train(imgs, cams, dv)
            o64z = ref.outputs_from(o64["prob"], o64["offset_raw"], dv.double(), "zero_to_one")
            st64 = m64.infer_streaming(imgs.double(), cams, dv.double())
            st32 = model.infer_streaming(imgs, cams, dv)
        top2 = o64["logits"].topk(2, dim=1).values
        gap = top2[:, 0] - top2[:, 1]
        for key in ("depth", "confidence", "expectation"):
            e_s = max_rel(st64[key], o64[key])
            assert e_s < 1e-9, (key, e_s)
        print(f"  run {name}: depths {[round(x, 4) for x in dv[0].tolist()]}")
        for key in ("logits", "prob", "offset_raw", "offset_units", "depth", "confidence", "expectation"):
            print(f"    f32 torch vs f64 golden, {key:<13}: max rel err {max_rel(o32[key], o64[key]):.2e}")
        for key in ("depth", "confidence", "expectation"):
            print(f"    f32 torch streaming vs f64 golden, {key:<11}: max rel err {max_rel(st32[key], o64[key]):.2e}")
        print(f"    top-2 logit gap: min {gap.min().item():.2e}, pixels with gap < 1e-3: {(gap < 1e-3).sum().item()}"
              f"; argmax histogram {torch.bincount(o64['prob'].argmax(1).flatten(), minlength=D).tolist()}")
        ff[f"{name}.depth_values"] = dv
        for key in ("logits", "prob", "offset_raw", "offset_units", "depth", "confidence", "expectation"):
            ff[f"{name}.{key}"] = f32(o64[key])
        ff[f"{name}.depth_zero_to_one"] = f32(o64z["depth"])
        ff[f"{name}.top2_gap"] = f32(gap)
    print()
    stats.report()
    print()
    total += save("full_forward.safetensors", ff)

    # -------------------------------------------------------------------- warp
    wt = {}
    C, Hw, Ww = 5, 12, 16
    kr = intr(14.0, 15.0, 7.5, 5.5)
    ks = intr(15.0, 14.5, 8.0, 6.0)
    cases = {
        # mild: source shifted right and a bit forward; at the near depths a band of the grid falls
        # outside the source image
        "a": (cam_pose(np.eye(3), [0, 0, 0]), cam_pose(rot([0, 1, 0.1], 6.0), [1.1, -0.2, 0.3]), [2.0, 3.5, 6.25]),
        # extreme: source turned ~60 deg and moved sideways: part of the plane is behind it
        "b": (cam_pose(rot([0, 0, 1], 10.0), [0, 0, 0]), cam_pose(rot([0.1, 1, 0], -75.0), [-1.5, 0, 3.0]), [3.5, 4.0, 5.0]),
    }
    for cname, ((r_r, t_r), (r_s, t_s), depths) in cases.items():
        src = torch.randn(1, C, Hw, Ww, generator=gen)
        cam_r = (t64(kr)[None], t64(r_r)[None], t64(t_r)[None])
        cam_s = (t64(ks)[None], t64(r_s)[None], t64(t_s)[None])
        us, vs, vals, outs = [], [], [], []
        for d in depths:
            u, v_, valid = ref.project_grid(*cam_r, *cam_s, torch.tensor([d], dtype=torch.float64), Hw, Ww)
            out = ref.sample_pixels(src.double(), u, v_, valid)
            man = ref.sample_pixels_manual(src.double(), u, v_, valid)
            assert (out - man).abs().max().item() < 1e-12, "grid_sample(align_corners=True) != pixel bilinear"
            u_raw, v_raw, _ = ref.project_grid(*cam_r, *cam_s, torch.tensor([d], dtype=torch.float64), Hw, Ww, clamp=False)
            us.append(u_raw)
            vs.append(v_raw)
            vals.append(valid)
            outs.append(out)
            pz = source_depth(cam_r, cam_s, d, Hw, Ww)
            assert (pz - ref.PZ_EPS).abs().min().item() > 1e-3, "p_z too close to the validity threshold"
            inside = valid & (u >= 0) & (u <= Ww - 1) & (v_ >= 0) & (v_ <= Hw - 1)
            print(f"warp case {cname} depth {d}: valid (p_z > 1e-6) {valid.double().mean().item():.2f}, "
                  f"fully inside {inside.double().mean().item():.2f}")
        wt.update({f"{cname}.src": src, f"{cname}.K_ref": cam_r[0], f"{cname}.R_ref": cam_r[1], f"{cname}.t_ref": cam_r[2],
                   f"{cname}.K_src": cam_s[0], f"{cname}.R_src": cam_s[1], f"{cname}.t_src": cam_s[2],
                   f"{cname}.depths": torch.tensor(depths, dtype=torch.float64),
                   f"{cname}.u": torch.stack(us), f"{cname}.v": torch.stack(vs),
                   f"{cname}.valid": torch.stack(vals).to(torch.uint8), f"{cname}.warped": f32(torch.stack(outs))})
    assert not bool(wt["b.valid"].all()) and bool(wt["b.valid"].any())
    total += save("warp.safetensors", wt)

    # -------------------------------------------------------------------- pieces (B=2, 12x20)
    Bp, Hp, Wp = 2, 12, 20
    feat_a = 0.7 * torch.randn(Bp, 32, Hp, Wp, generator=gen)
    feat_b = feat_a + 0.8 * torch.randn(Bp, 32, Hp, Wp, generator=gen)
    sq = ((feat_b - feat_a) ** 2).to(torch.float32)
    with torch.no_grad():
        g_out = m64.gatenet(sq.double())
    total += save("gate.safetensors", {"input": sq, "output": f32(g_out), **prefixed(sd, "gatenet.")})

    # cost over V=3
    ref_f = feat_a
    warped = torch.stack([feat_b, feat_a + 0.5 * torch.randn(Bp, 32, Hp, Wp, generator=gen)], 1).to(torch.float32)
    with torch.no_grad():
        gated, ws = ref.gated_cost(m64.gatenet, ref_f.double(), [warped[:, i].double() for i in range(2)])
        var = ref.variance_cost(ref_f.double(), [warped[:, i].double() for i in range(2)])
    total += save("cost.safetensors", {"ref": f32(ref_f), "warped": warped, "gate_weights": f32(torch.stack(ws, 1)),
                                      "gated": f32(gated), "variance": f32(var), **prefixed(sd, "gatenet.")})

    # ConvLSTM cells, nonzero state
    cl = {}
    for i in (0, 4):
        cell = m64.cost_regularization.cell_list[i]
        cin = ref.HuLstm.INPUT_DIM[i]
        hid = ref.HuLstm.HIDDEN_DIM[i]
        # cell 0 reads -cost; cell 4 reads cat[deconv(h3), h0], post-ReLU and tanh-bounded: use [0, 1)
        x = (-sq).to(torch.float32) if i == 0 else torch.rand(Bp, cin, Hp, Wp, generator=gen)
        hh = (torch.tanh(torch.randn(Bp, hid, Hp, Wp, generator=gen)) * 0.8).to(torch.float32)
        cc = (1.5 * torch.randn(Bp, hid, Hp, Wp, generator=gen)).to(torch.float32)
        with torch.no_grad():
            hn, cn = cell(x.double(), (hh.double(), cc.double()))
        cl.update({f"cell{i}.x": x, f"cell{i}.h": hh, f"cell{i}.c": cc, f"cell{i}.h_next": f32(hn), f"cell{i}.c_next": f32(cn)})
        cl.update(prefixed(sd, f"cost_regularization.cell_list.{i}."))
    total += save("convlstm_cell.safetensors", cl)

    # HU-LSTM, two steps from zero
    x1 = (-sq).to(torch.float32)
    x2 = (-((feat_a - feat_a.roll(1, -1)) ** 2)).to(torch.float32)
    hu = {"x1": x1, "x2": x2}
    with torch.no_grad():
        st = m64.cost_regularization.zero_state(Bp, Hp, Wp, x1.double())
        for s, x in ((1, x1), (2, x2)):
            logit, _, st = m64.cost_regularization(x.double(), st)
            hu[f"step{s}.logit"] = f32(logit)
            for j, (hj, cj) in enumerate(st):
                hu[f"step{s}.h{j}"] = f32(hj)
                hu[f"step{s}.c{j}"] = f32(cj)
    hu.update(prefixed(sd, "cost_regularization."))
    total += save("hu_lstm_step.safetensors", hu)

    # DRENet
    img = ref.standardise(rng_images(gen, 2, 20, 28)).to(torch.float32)
    with torch.no_grad():
        fo = m64.feature(img.double())
    total += save("drenet.safetensors", {"input": img, "output": f32(fo), **prefixed(sd, "feature.")})

    # Offset head
    Do = 6
    states = (torch.sigmoid(torch.randn(Bp, 8, Do, Hp, Wp, generator=gen)) *
              torch.tanh(1.5 * torch.randn(Bp, 8, Do, Hp, Wp, generator=gen))).to(torch.float32)
    dv = torch.tensor([[3.0 + 0.25 * i for i in range(Do)],
                       list(reversed([1.0 / (1 / 2.0 + a / (Do - 1) * (1 / 10.0 - 1 / 2.0)) for a in range(Do)]))],
                      dtype=torch.float32)
    with torch.no_grad():
        raw = m64.offset_head(states.double())
    total += save("offset_head.safetensors", {
        "states": states, "raw": f32(raw), "u_symmetric_half": f32(ref.bound_offset(raw, "symmetric_half")),
        "u_zero_to_one": f32(ref.bound_offset(raw, "zero_to_one")), "depth_values": dv,
        "spacing": f32(ref.spacing(dv.double())), **prefixed(sd, "offset_head.")})
    print(f"total {total} bytes")
    assert total < 6_000_000

    if args.pth:
        os.makedirs(args.pth, exist_ok=True)
        p = Path(args.pth) / "checkpoint.pth"
        torch.save({"epoch": 0, "model": {k: v.clone() for k, v in sd.items()}}, p)
        print(f"wrote {p} (D²HC layout; not for committing)")

    if args.check:
        bad = []
        for f in sorted(DATA.iterdir()):
            a = hashlib.sha256(f.read_bytes()).hexdigest()
            b = hashlib.sha256((committed / f.name).read_bytes()).hexdigest() if (committed / f.name).exists() else None
            same_tensors = False
            if b is not None and a != b:
                ta, tb = load_file(str(f)), load_file(str(committed / f.name))
                same_tensors = ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)
            print(f"{f.name}: {'same bytes' if a == b else 'same tensors' if same_tensors else 'DIFFERENT'}")
            if a != b and not same_tensors:
                bad.append(f.name)
        sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
