"""The five reliability cues of Eq. 2, each computed from the model's own outputs and mapped to [0, 1].

Rules (one function each; `None` means the cue is unavailable and Eq. 2 renormalises the alphas):
- IoU_t  `iou_cue`: soft IoU sum(min) / sum(max) between the BEV occupancy of this frame (sigmoid of the
  segmentation logits, all classes) and the previous frame's occupancy warped to the current pose,
  over the cells the previous grid covered. Both empty: 1. First frame of a scene: None.
- Conf_t `conf_cue`: at the k most object-like BEV cells (top-k local maxima of the class-max
  centre heatmap, or the top-k query scores), by `rca.conf_cue`: "decisive" (default, not the paper's
  rule) the decisiveness |2p - 1| of the detection score p, averaged: a trained detector is decisive
  (objects near 1, background near 0) on clean input and hesitant (p near 0.5) on corrupted input, and
  the rule does not depend on how many objects a scene has; "mean" (the paper's "mean detection
  confidence") the mean of p, which is low on a clean frame with few objects.
- H_t    `entropy_cue`: mean binary entropy of the segmentation probabilities over cells and classes,
  divided by ln 2 (so in [0, 1]).
- S_t    `stability_cue`: tracks propagated from the previous frame (score >= thr) against this
  frame's detections (heatmap peaks with score >= thr); greedy one-to-one matching by distance within
  `radius` metres; S = matched / max(#tracks, #detections), 1 when both sets are empty.
- P_t    `clarity_cue`: per camera on the de-normalised image (ImageNet mean/std undone, [0, 1] RGB ->
  luma), the product of five terms, then the mean over cameras:
    sharpness  1 - ramp(blur, B_LO, B_HI), blur = no-reference blur effect (Crete-Roffet et al. 2007:
               how little a 9-tap box re-blur lowers neighbour differences; 0 sharp .. 1 blurred);
    noise      1 / (1 + (sigma / SIGMA0)^4), sigma = Immerkaer's (1996) Laplacian-difference estimate;
    exposure   ramp(mean, M_LO, M_LO + M_RAMP) * (1 - ramp(mean, M_HI - M_RAMP, M_HI));
    clipping   1 - ramp(fraction of pixels <= 2/255 or >= 253/255, 0, CLIP_MAX);
    contrast   ramp(std of luma, 0, STD_OK).
  Calibration (tests/model/test_rca.py::test_clarity_calibration): on procedurally drawn street-like frames,
  clean frames score > 0.85; Gaussian blur sigma 4, motion blur 15 px, Gaussian noise sigma 0.18,
  brightness +0.5, low light x0.2, contrast x0.1 and black cameras score < 0.85. On the synthetic
  nuScenes set (mini_val, tiny-preset input 6 x 128x352, 20 frames each, `rctad synth` defaults) the
  blur effect of clean cameras spans 0.38-0.65 (5th-95th percentile, median 0.48) and of motion blur
  severity 2 0.57-0.78 (median 0.67), which set B_LO / B_HI; frame means of P_t measured there:
  clean 0.85, motion blur s2 0.49 / s4 0.29, Gaussian blur s4 0.30, Gaussian noise s2 0.16, low light
  s4 0.70, camera crash 0.0; brightness (0.90) and patches (0.99) are left to the other cues.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
B_LO, B_HI = 0.55, 0.78          # blur effect: <= B_LO sharp (term 1), >= B_HI blurred (term 0)
SIGMA0 = 0.05                    # noise std (of [0, 1] luma) at which the noise term is 0.5
M_LO, M_HI, M_RAMP = 0.04, 0.90, 0.10   # mean luma: 0 below M_LO / above M_HI, 1 inside the ramps
CLIP_MAX = 0.30                  # fraction of clipped pixels at which the clipping term reaches 0
STD_OK = 0.06                    # luma std at and above which the contrast term is 1
_LN2 = math.log(2.0)


def ramp(x: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
    """0 at and below lo, 1 at and above hi, linear between."""
    return ((x - lo) / (hi - lo)).clamp(0.0, 1.0)


# ---- IoU_t ----------------------------------------------------------------------------------------
def occupancy(seg_logits: torch.Tensor) -> torch.Tensor:
    """(..., K, H, W) segmentation logits -> occupancy probabilities in [0, 1]."""
    return torch.sigmoid(seg_logits.float())


def iou_cue(occ: torch.Tensor, prev_occ_warped: torch.Tensor | None, mask: torch.Tensor | None = None):
    """IoU_t: occ, prev_occ_warped (K, H, W) in [0, 1]; mask (1, H, W) of cells the warp covered."""
    if prev_occ_warped is None:
        return None
    m = torch.ones_like(occ[:1]) if mask is None else mask.to(occ.dtype)
    inter = (torch.minimum(occ, prev_occ_warped) * m).sum()
    union = (torch.maximum(occ, prev_occ_warped) * m).sum()
    return 1.0 if float(union) <= 1e-6 else float((inter / union).clamp(0.0, 1.0))


# ---- Conf_t ---------------------------------------------------------------------------------------
def heatmap_peaks(heatmap_logits: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(K, H, W) logits -> top-k local-maximum scores (k,) and their flat cell indices (k,)."""
    p = torch.sigmoid(heatmap_logits.float()).amax(dim=0, keepdim=True)           # (1, H, W)
    peak = p * (F.max_pool2d(p[None], 3, stride=1, padding=1)[0] == p)              # (1, H, W)
    scores, idx = peak.flatten().topk(min(k, peak.numel()))
    return scores, idx


CONF_RULES = ("decisive", "mean")


def conf_cue(heatmap_logits: torch.Tensor | None = None, det_logits: torch.Tensor | None = None,
             k: int = 10, rule: str = "decisive"):
    """Conf_t from the centre heatmap (K, H, W) or, without it, the query logits (Q, classes), at the
    top-k scores p: mean |2p - 1| ("decisive") or mean p ("mean", the paper's wording)."""
    if rule not in CONF_RULES:
        raise ValueError(f"conf_cue rule must be one of {CONF_RULES}, got {rule!r}")
    if heatmap_logits is not None:
        scores, _ = heatmap_peaks(heatmap_logits, k)
    elif det_logits is not None:
        scores = torch.sigmoid(det_logits.float()).amax(dim=-1).topk(min(k, det_logits.shape[0])).values
    else:
        return None
    values = (2.0 * scores - 1.0).abs() if rule == "decisive" else scores
    return float(values.mean().clamp(0.0, 1.0))


# ---- H_t ------------------------------------------------------------------------------------------
def entropy_cue(seg_logits: torch.Tensor | None):
    """H_t: (K, H, W) logits -> mean binary entropy / ln 2 in [0, 1]."""
    if seg_logits is None:
        return None
    p = occupancy(seg_logits).clamp(1e-6, 1 - 1e-6)
    h = -(p * p.log() + (1 - p) * (1 - p).log()) / _LN2
    return float(h.mean().clamp(0.0, 1.0))


# ---- S_t ------------------------------------------------------------------------------------------
def stability_cue(track_xy: torch.Tensor | None, det_xy: torch.Tensor | None, radius: float):
    """S_t: tracks (N, 2) vs detections (M, 2) in ego metres; greedy matching within radius."""
    if track_xy is None or det_xy is None:
        return None
    n, m = track_xy.shape[0], det_xy.shape[0]
    if max(n, m) == 0:
        return 1.0
    if min(n, m) == 0:
        return 0.0
    d = torch.cdist(track_xy.float(), det_xy.float()).flatten()                     # (N * M,)
    used_t, used_d, matched = set(), set(), 0
    for flat in d.argsort().tolist():
        if float(d[flat]) > radius:
            break
        i, j = divmod(flat, m)
        if i not in used_t and j not in used_d:
            used_t.add(i)
            used_d.add(j)
            matched += 1
    return matched / max(n, m)


def peak_positions(heatmap_logits: torch.Tensor, k: int, thr: float, cell_xy: torch.Tensor) -> torch.Tensor:
    """Ego (x, y) (M, 2) of the top-k heatmap peaks scoring >= thr; cell_xy (H, W, 2) cell centres."""
    scores, idx = heatmap_peaks(heatmap_logits, k)
    return cell_xy.reshape(-1, 2).to(scores.device)[idx[scores >= thr]]


# ---- P_t ------------------------------------------------------------------------------------------
def denormalise(images: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) ImageNet-normalised -> [0, 1] RGB."""
    mean = torch.tensor(IMAGENET_MEAN, device=images.device).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD, device=images.device).view(3, 1, 1)
    return (images.float() * std + mean).clamp(0.0, 1.0)


def luma(rgb: torch.Tensor) -> torch.Tensor:
    """(N, 3, H, W) -> (N, 1, H, W) Rec. 601 luma."""
    w = torch.tensor([0.299, 0.587, 0.114], device=rgb.device).view(1, 3, 1, 1)
    return (rgb * w).sum(dim=1, keepdim=True)


def blur_effect(gray: torch.Tensor) -> torch.Tensor:
    """(N, 1, H, W) -> (N,) no-reference blur in [0, 1] (max of the vertical and horizontal measures)."""
    out = []
    for dim, kernel in ((2, (9, 1)), (3, (1, 9))):
        box = F.avg_pool2d(gray, kernel, stride=1, padding=(kernel[0] // 2, kernel[1] // 2),
                           count_include_pad=False)
        d_f = gray.diff(dim=dim).abs()
        d_b = box.diff(dim=dim).abs()
        s_f = d_f.sum(dim=(1, 2, 3))
        s_v = (d_f - d_b).clamp_min(0).sum(dim=(1, 2, 3))
        out.append(torch.where(s_f > 1e-8, (s_f - s_v) / s_f.clamp_min(1e-8), torch.ones_like(s_f)))
    return torch.maximum(out[0], out[1])


def noise_sigma(gray: torch.Tensor) -> torch.Tensor:
    """(N, 1, H, W) -> (N,) noise std by Immerkaer's mask [[1,-2,1],[-2,4,-2],[1,-2,1]]."""
    k = torch.tensor([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]], device=gray.device)
    resp = F.conv2d(gray, k.view(1, 1, 3, 3)).abs()                                  # (N, 1, H-2, W-2)
    return math.sqrt(math.pi / 2.0) * resp.mean(dim=(1, 2, 3)) / 6.0


def clarity_terms(images: torch.Tensor) -> dict[str, torch.Tensor]:
    """(N, 3, H, W) normalised images -> each clarity term (N,) in [0, 1]."""
    gray = luma(denormalise(images))                                                 # (N, 1, H, W)
    mean = gray.mean(dim=(1, 2, 3))
    clipped = ((gray <= 2 / 255) | (gray >= 253 / 255)).float().mean(dim=(1, 2, 3))
    return {
        "sharpness": 1.0 - ramp(blur_effect(gray), B_LO, B_HI),
        "noise": 1.0 / (1.0 + (noise_sigma(gray) / SIGMA0) ** 4),
        "exposure": ramp(mean, M_LO, M_LO + M_RAMP) * (1.0 - ramp(mean, M_HI - M_RAMP, M_HI)),
        "clipping": 1.0 - ramp(clipped, 0.0, CLIP_MAX),
        "contrast": ramp(gray.std(dim=(1, 2, 3)), 0.0, STD_OK),
    }


def clarity_per_camera(images: torch.Tensor) -> torch.Tensor:
    """(N, 3, H, W) -> (N,) product of the clarity terms."""
    terms = clarity_terms(images)
    out = torch.ones_like(terms["noise"])
    for t in terms.values():
        out = out * t
    return out


def clarity_cue(images: torch.Tensor) -> float:
    """P_t: (cams, 3, H, W) ImageNet-normalised images of one frame -> mean camera clarity in [0, 1]."""
    with torch.no_grad():
        return float(clarity_per_camera(images).mean().clamp(0.0, 1.0))


def calibrate_cues(cues: dict, reference: list[float], keys: tuple[str, ...],
                   floor: list[float] | None = None) -> dict:
    """Each cue mapped by this model's two calibration points, so that a typical clean frame scores 1
    on every cue and a frame with no usable signal 0 (the paper calibrates on the validation set).

    With g the goodness of a cue (the cue itself; 1 - H for the entropy), g_ref its low quantile over
    clean training frames (`train.cue_reference_quantile`, 5 %) and g_0 its median over the same frames with
    every camera black (the floor):
    g' = clip((g - g_0) / (g_ref - g_0), 0, 1), and H' = 1 - g'. Without a floor (or when it is not
    below the reference) g_0 = 0, i.e. g' = min(1, g / g_ref). A cue whose clean reference is no better
    than its floor (g_ref <= g_0, e.g. S_t of a model that tracks nothing yet, g_ref = 0) has no
    evidence to give and scores its neutral value 1 (it must not push every clean frame below tau).
    A NaN reference (not calibrated) or a missing cue leaves the cue as it is. See `rctad.train.calibrate`."""
    out = dict(cues)
    floor = floor or [float("nan")] * len(keys)
    for key, ref, low in zip(keys, reference, floor):
        value = cues.get(key)
        if value is None or not math.isfinite(ref):
            continue
        flip = key == "entropy"
        g, g_ref = (1.0 - float(value), 1.0 - ref) if flip else (float(value), ref)
        g_0 = (1.0 - low if flip else low) if math.isfinite(low) else 0.0
        if g_0 >= g_ref - 1e-6:
            g_0 = 0.0
        if g_ref - g_0 <= 1e-6:   # no signal on this model's clean frames (e.g. S_t with no tracks yet):
            out[key] = 0.0 if flip else 1.0   # the cue carries no evidence, so it is neutral (good)
            continue
        g_new = min(1.0, max(0.0, (g - g_0) / (g_ref - g_0)))
        out[key] = 1.0 - g_new if flip else g_new
    return out
