"""PyTorch reference implementation of the awmvs network (docs/network.md).

Written from the spec, not copied from D²HC-RMVSNet; only the module *structure* (field names,
nn.Sequential indices) follows D²HC's `DrMVSNet` so that `state_dict()` keys are identical.

Used by `tests/golden/make_golden.py` (golden data for the Rust crate `awmvs-net`) and by
`benches/pytorch_net_bench.py`. Works in float32 or float64 (`model.double()`).
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

FEAT_CH = 32
GROUP_CHANNEL = 8
GN_EPS = 1e-5
PZ_EPS = 1e-6  # p_z <= this: behind the source camera, the sample is 0
OFFSET_RANGES = {"symmetric_half": (-0.5, 0.5), "zero_to_one": (0.0, 1.0)}


def gn(c: int) -> nn.GroupNorm:
    """GroupNorm with max(1, C/8) groups, eps 1e-5, affine."""
    return nn.GroupNorm(max(1, c // GROUP_CHANNEL), c, eps=GN_EPS, affine=True)


def convgnrelu(i: int, o: int, k: int = 3, d: int = 1) -> nn.Sequential:
    """Keys `<name>.0.{weight,bias}` (conv), `<name>.1.{weight,bias}` (norm)."""
    return nn.Sequential(nn.Conv2d(i, o, k, padding=d * (k - 1) // 2, dilation=d), gn(o), nn.ReLU())


# --------------------------------------------------------------------------------------------
# DRENet: [N, 3, H, W] -> [N, 32, H, W], no downsampling
# --------------------------------------------------------------------------------------------
class DreNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv0_0 = convgnrelu(3, 16, d=1)
        self.conv0_1 = convgnrelu(16, 32, d=1)
        self.conv0_2 = convgnrelu(32, 32, d=2)
        self.conv0_3 = convgnrelu(32, 32, d=1)  # branch A
        self.conv1_1 = convgnrelu(32, 32, d=3)  # branch B
        self.conv1_2 = convgnrelu(32, 32, d=1)
        self.conv2_1 = convgnrelu(32, 32, d=4)  # branch C
        self.conv2_2 = convgnrelu(32, 32, d=1)
        self.conv = nn.Conv2d(96, 32, 3, padding=1)  # no norm, no ReLU

    def forward(self, x):
        x = self.conv0_2(self.conv0_1(self.conv0_0(x)))
        a = self.conv0_3(x)
        b = self.conv1_2(self.conv1_1(x))
        c = self.conv2_2(self.conv2_1(x))
        return self.conv(torch.cat([a, b, c], 1))


# --------------------------------------------------------------------------------------------
# Gate: [N, 32, H, W] -> [N, 1, H, W] in (0, 1)
# --------------------------------------------------------------------------------------------
class ResBlockGn(nn.Module):
    """relu(stem(x) + x), stem = convgnrelu 1x1, Conv2d 1x1, GroupNorm."""

    def __init__(self, c: int):
        super().__init__()
        self.stem = nn.Sequential(convgnrelu(c, c, k=1), nn.Conv2d(c, c, 1), gn(c))

    def forward(self, x):
        return F.relu(self.stem(x) + x)


def make_gatenet() -> nn.Sequential:
    return nn.Sequential(convgnrelu(FEAT_CH, 4, k=3), ResBlockGn(4), nn.Conv2d(4, 1, 1), nn.Sigmoid())


# --------------------------------------------------------------------------------------------
# ConvLSTM cell and the 5-cell U (HU-LSTM)
# --------------------------------------------------------------------------------------------
class ConvLstmCell(nn.Module):
    def __init__(self, input_dim: int, hidden_dim: int):
        super().__init__()
        self.hidden_dim = hidden_dim
        self.conv = nn.Conv2d(input_dim + hidden_dim, 4 * hidden_dim, 3, padding=1)

    def forward(self, x, state):
        h, c = state
        z = self.conv(torch.cat([x, h], 1))
        zi, zf, zo, zg = torch.split(z, self.hidden_dim, dim=1)
        c_next = torch.sigmoid(zf) * c + torch.sigmoid(zi) * torch.tanh(zg)
        h_next = torch.sigmoid(zo) * torch.tanh(c_next)
        return h_next, c_next


class DeConvGnRelu(nn.Module):
    def __init__(self, i: int, o: int):
        super().__init__()
        self.conv = nn.ConvTranspose2d(i, o, 3, stride=2, padding=1, output_padding=1)
        self.gn = gn(o)

    def forward(self, x):
        return F.relu(self.gn(self.conv(x)))


class HuLstm(nn.Module):
    INPUT_DIM = [32, 16, 16, 32, 32]
    HIDDEN_DIM = [16, 16, 16, 16, 8]
    SCALE = [1, 2, 4, 2, 1]

    def __init__(self):
        super().__init__()
        self.cell_list = nn.ModuleList(ConvLstmCell(i, h) for i, h in zip(self.INPUT_DIM, self.HIDDEN_DIM))
        self.deconv_0 = DeConvGnRelu(16, 16)
        self.deconv_1 = DeConvGnRelu(16, 16)
        self.conv_0 = nn.Conv2d(8, 1, 3, padding=1)

    def zero_state(self, b, h, w, like: torch.Tensor):
        assert h % 4 == 0 and w % 4 == 0, "HU-LSTM needs H, W multiples of 4"
        st = []
        for hid, s in zip(self.HIDDEN_DIM, self.SCALE):
            z = like.new_zeros(b, hid, h // s, w // s)
            st.append((z, z.clone()))
        return st

    def forward(self, x, state):
        """One slice. Returns (logit [B,1,H,W], h4 [B,8,H,W], new state list of 5 (h, c))."""
        cl = self.cell_list
        h0, c0 = cl[0](x, state[0])
        h1, c1 = cl[1](F.max_pool2d(h0, 2, 2), state[1])
        h2, c2 = cl[2](F.max_pool2d(h1, 2, 2), state[2])
        h3, c3 = cl[3](torch.cat([self.deconv_0(h2), h1], 1), state[3])
        h4, c4 = cl[4](torch.cat([self.deconv_1(h3), h0], 1), state[4])
        return self.conv_0(h4), h4, [(h0, c0), (h1, c1), (h2, c2), (h3, c3), (h4, c4)]


# --------------------------------------------------------------------------------------------
# Offset head: [B, 8, D, H, W] -> raw [B, D, H, W]
# --------------------------------------------------------------------------------------------
class OffsetHead(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv0 = nn.Conv3d(8, 8, 3, padding=1)
        self.conv1 = nn.Conv3d(8, 1, 3, padding=1)

    def forward(self, s):
        return self.conv1(F.relu(self.conv0(s))).squeeze(1)


def bound_offset(raw, offset_range: str = "symmetric_half"):
    lo, hi = OFFSET_RANGES[offset_range]
    return lo + (hi - lo) * (torch.tanh(raw) + 1.0) / 2.0


def spacing(depths: torch.Tensor) -> torch.Tensor:
    """[B, D] -> [B, D]: mean distance to the neighbouring planes, one-sided at the ends."""
    diff = (depths[:, 1:] - depths[:, :-1]).abs()
    s = torch.empty_like(depths)
    s[:, 0] = diff[:, 0]
    s[:, -1] = diff[:, -1]
    if depths.shape[1] > 2:
        s[:, 1:-1] = 0.5 * (depths[:, 2:] - depths[:, :-2]).abs()
    return s


# --------------------------------------------------------------------------------------------
# Warping (pixel-coordinate bilinear, zeros outside, exact align_corners=True normalisation)
# --------------------------------------------------------------------------------------------
def project_grid(k_ref, r_ref, t_ref, k_src, r_src, t_src, depth, h, w, clamp=True):
    """Cameras [B,3,3] / [B,3], depth [B]. Returns (u_s, v_s, valid) [B, H, W] in the dtype of
    the cameras (float64 in the golden data: cameras are geometry, not network tensors).
    Invalid samples are parked at -10 px; with `clamp`, valid ones are clamped to
    [-10, W+10] x [-10, H+10] (still fully outside, so sampling is unchanged)."""
    dt = k_ref.dtype
    r_rel = r_src @ r_ref.transpose(1, 2)
    t_rel = t_src - (r_rel @ t_ref.unsqueeze(-1)).squeeze(-1)
    ys, xs = torch.meshgrid(torch.arange(h, dtype=dt), torch.arange(w, dtype=dt), indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(h * w, dtype=dt)], 0)  # [3, HW]
    rays = torch.linalg.inv(k_ref) @ pix  # [B, 3, HW]
    pts = (r_rel @ rays) * depth.to(dt).view(-1, 1, 1) + t_rel.unsqueeze(-1)
    p = k_src @ pts
    pz = p[:, 2]
    valid = pz > PZ_EPS
    safe = torch.where(valid, pz, torch.ones_like(pz))
    # Invalid or absurdly far samples are parked at -10 px: every tap is outside, so they read 0.
    u = torch.where(valid, p[:, 0] / safe, torch.full_like(pz, -10.0))
    v = torch.where(valid, p[:, 1] / safe, torch.full_like(pz, -10.0))
    if clamp:
        u = u.clamp(-10.0, w + 10.0)
        v = v.clamp(-10.0, h + 10.0)
    b = k_ref.shape[0]
    return u.view(b, h, w), v.view(b, h, w), valid.view(b, h, w)


def sample_pixels(src, u, v, valid):
    """Bilinear sampling of src [B,C,H,W] at pixel coordinates via grid_sample(align_corners=True)."""
    h, w = src.shape[-2:]
    gx = u / ((w - 1) / 2) - 1
    gy = v / ((h - 1) / 2) - 1
    grid = torch.stack([gx, gy], -1).to(src.dtype)
    out = F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out * valid.unsqueeze(1).to(src.dtype)


def sample_pixels_manual(src, u, v, valid):
    """Independent pixel-space bilinear sampler (4 taps, zero outside) to cross-check grid_sample."""
    b, c, h, w = src.shape
    x0 = torch.floor(u)
    y0 = torch.floor(v)
    out = torch.zeros(b, c, *u.shape[1:], dtype=src.dtype)
    flat = src.reshape(b, c, h * w)
    for dx in (0, 1):
        for dy in (0, 1):
            xi = x0 + dx
            yi = y0 + dy
            wt = (1 - (u - xi).abs()) * (1 - (v - yi).abs())
            inside = (xi >= 0) & (xi <= w - 1) & (yi >= 0) & (yi <= h - 1)
            idx = (yi.clamp(0, h - 1) * w + xi.clamp(0, w - 1)).long().view(b, 1, -1).expand(b, c, -1)
            tap = torch.gather(flat, 2, idx).view(b, c, *u.shape[1:])
            out = out + tap * (wt * inside).unsqueeze(1).to(src.dtype)
    return out * valid.unsqueeze(1).to(src.dtype)


def warp(src, cam_ref, cam_src, depth):
    """src [B,C,H,W]; cam_* = (K [B,3,3], R [B,3,3], t [B,3]); depth [B] -> [B,C,H,W]."""
    h, w = src.shape[-2:]
    u, v, valid = project_grid(*cam_ref, *cam_src, depth, h, w)
    return sample_pixels(src, u, v, valid)


# --------------------------------------------------------------------------------------------
# Cost
# --------------------------------------------------------------------------------------------
def gated_cost(gatenet, ref, warped):
    """ref [B,C,H,W], warped list of V-1 [B,C,H,W]. Returns (cost, [w_i])."""
    acc = 0
    ws = []
    for wf in warped:
        sq = (wf - ref) ** 2
        wi = gatenet(sq)
        ws.append(wi)
        acc = acc + (1 + wi) * sq
    return acc / len(warped), ws


def variance_cost(ref, warped):
    vols = [ref] + list(warped)
    n = len(vols)
    s = sum(vols)
    s2 = sum(f * f for f in vols)
    return s2 / n - (s / n) ** 2


# --------------------------------------------------------------------------------------------
# The whole model
# --------------------------------------------------------------------------------------------
class AwmvsNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.feature = DreNet()
        self.gatenet = make_gatenet()
        self.cost_regularization = HuLstm()
        self.offset_head = OffsetHead()

    def features(self, imgs):
        b, v = imgs.shape[:2]
        f = self.feature(imgs.flatten(0, 1))
        return f.view(b, v, *f.shape[1:])

    def slice_cost(self, feats, cams, depth, cost="gated"):
        """feats [B,V,C,H,W]; cams (K [B,V,3,3], R [B,V,3,3], t [B,V,3]); depth [B]."""
        k, r, t = cams
        ref = feats[:, 0]
        cref = (k[:, 0], r[:, 0], t[:, 0])
        warped = [warp(feats[:, i], cref, (k[:, i], r[:, i], t[:, i]), depth) for i in range(1, feats.shape[1])]
        if cost == "gated":
            return gated_cost(self.gatenet, ref, warped)[0]
        return variance_cost(ref, warped)

    def forward_train(self, imgs, cams, depths, cost="gated", offset_range="symmetric_half"):
        """imgs [B,V,3,H,W] (standardised); depths [B,D] (sweep order). Returns a dict."""
        feats = self.features(imgs)
        b, _, _, h, w = feats.shape
        state = self.cost_regularization.zero_state(b, h, w, feats)
        logits, h4s = [], []
        for d in range(depths.shape[1]):
            c = self.slice_cost(feats, cams, depths[:, d], cost)
            logit, h4, state = self.cost_regularization(-c, state)
            logits.append(logit[:, 0])
            h4s.append(h4)
        logits = torch.stack(logits, 1)  # [B,D,H,W]
        states = torch.stack(h4s, 2)  # [B,8,D,H,W]
        prob = torch.softmax(logits, 1)
        raw = self.offset_head(states)
        return dict(logits=logits, prob=prob, offset_raw=raw, **outputs_from(prob, raw, depths, offset_range))

    @torch.no_grad()
    def infer_streaming(self, imgs, cams, depths, cost="gated", offset_range="symmetric_half"):
        """One pass over the slices: online softmax + ring of 3 h4 and 3 relu(conv0) states."""
        feats = self.features(imgs)
        b, _, _, h, w = feats.shape
        nd = depths.shape[1]
        sp = spacing(depths)
        state = self.cost_regularization.zero_state(b, h, w, feats)
        oh = self.offset_head
        lo, hi = OFFSET_RANGES[offset_range]
        zero8 = feats.new_zeros(b, 8, h, w)

        def conv_slice(conv, window):  # window: 3 tensors [B,C,H,W] at k-1, k, k+1
            x = torch.stack(window, 2)  # [B,C,3,H,W]
            return F.conv3d(x, conv.weight, conv.bias, padding=(0, 1, 1))[:, :, 0]

        acc = dict(m=None, s=None, e=None, best=None, depth=None)
        h4_ring = [zero8, zero8, zero8]  # h4 at d-2, d-1, d
        a_ring = [zero8, zero8, zero8]  # relu(conv0) at d-3, d-2, d-1
        logit_ring = {}

        def consume(k, logit, raw):
            dk = depths[:, k].view(b, 1, 1)
            u = lo + (hi - lo) * (torch.tanh(raw) + 1) / 2
            dep = dk + u * sp[:, k].view(b, 1, 1)
            if acc["m"] is None:
                acc.update(m=logit, s=torch.ones_like(logit), e=dk.expand_as(logit).clone(), best=logit, depth=dep)
                return
            m_new = torch.maximum(acc["m"], logit)
            scale = torch.exp(acc["m"] - m_new)
            p = torch.exp(logit - m_new)
            acc["s"] = acc["s"] * scale + p
            acc["e"] = acc["e"] * scale + p * dk
            acc["m"] = m_new
            better = logit > acc["best"]
            acc["best"] = torch.where(better, logit, acc["best"])
            acc["depth"] = torch.where(better, dep, acc["depth"])

        def push_h4(h4, mid):
            """Push h4 of slice mid+1; compute relu(conv0) at slice mid (zero outside [0, D));
            return the raw offset of slice mid-1."""
            h4_ring.pop(0)
            h4_ring.append(h4)
            a = F.relu(conv_slice(oh.conv0, h4_ring)) if 0 <= mid < nd else zero8
            a_ring.pop(0)
            a_ring.append(a)
            return conv_slice(oh.conv1, a_ring)[:, 0]  # conv1 at the middle of a_ring

        for d in range(nd):
            c = self.slice_cost(feats, cams, depths[:, d], cost)
            logit, h4, state = self.cost_regularization(-c, state)
            logit_ring[d] = logit[:, 0]
            raw = push_h4(h4, d - 1)  # raw offset of slice d-2
            if d >= 2:
                consume(d - 2, logit_ring.pop(d - 2), raw)
        for k in range(max(0, nd - 2), nd):  # flush the last two slices
            raw = push_h4(zero8, k + 1)
            consume(k, logit_ring.pop(k), raw)
        return dict(depth=acc["depth"], confidence=1.0 / acc["s"], expectation=acc["e"] / acc["s"])


def outputs_from(prob, raw, depths, offset_range):
    b, nd = depths.shape
    u = bound_offset(raw, offset_range)
    sp = spacing(depths)
    m = prob.argmax(1, keepdim=True)  # first maximum on ties
    dm = torch.gather(depths.view(b, nd, 1, 1).expand_as(prob), 1, m)
    um = torch.gather(u, 1, m)
    sm = torch.gather(sp.view(b, nd, 1, 1).expand_as(prob), 1, m)
    return dict(
        offset_units=u,
        depth=(dm + um * sm)[:, 0],
        confidence=torch.gather(prob, 1, m)[:, 0],
        expectation=(prob * depths.view(b, nd, 1, 1)).sum(1),
    )


def standardise(img):
    """[..., 3, H, W]: per image and channel (x - mean) / sqrt(var + 1e-8), population variance."""
    mean = img.mean(dim=(-2, -1), keepdim=True)
    var = img.var(dim=(-2, -1), keepdim=True, unbiased=False)
    return (img - mean) / torch.sqrt(var + 1e-8)


def count_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())
