#!/usr/bin/env python3
"""Measure the ground truth in truth.json: each coin's centre and radius in coins.png.

Independent of labrun: scikit-image, SciPy and NumPy only. Not run by CI. To re-run:

    python3 -m venv skenv && skenv/bin/pip install scikit-image
    skenv/bin/python measure.py            # writes truth.json beside this file
    skenv/bin/python measure.py --check    # also draws check.png (3x zoom, not committed)

For each coin, by hand: a bounding box (BOXES, read off the image at 3x zoom). From the box
an initial circle (its centre, half its mean side), then two independent edge measurements:

A. rays: 720 rays from the current centre; along each, the smoothed image (Gaussian sigma 1)
   is sampled every 0.1 px over radii [0.75 r, 1.25 r] and differentiated; the edge is the
   largest outward bright-to-dark step (coins are bright on a dark ground), refined to
   sub-pixel by a parabola through the three samples around the peak. A RANSAC circle fit
   (skimage.measure.CircleModel, residual threshold 1 px) then a least-squares fit on the
   inliers; the rays are cast again from the new centre over [0.85 r, 1.15 r], twice.
B. Canny: skimage.feature.canny at sigma 2 on the whole image; the edge pixels within
   0.12 r of circle A whose gradient points outward from its centre within 35 degrees and
   goes bright to dark; RANSAC CircleModel (threshold 1 px) and least squares on the
   inliers.

The truth is fit A (sub-pixel points). Per coin, uncertainty_px is the root sum of squares
of: the distance between the centres of A and B; the spread of the centre when fit A is
redone on each half of the rim (the four half-circles starting at 0, 90, 180, 270 degrees;
largest distance from the full fit), which is what an out-of-round rim does to the centre;
and the statistical error rms*sqrt(2/n). Coins are rejected when the rim is not round enough
(RMS residual of fit A over 1.0 px, or fewer than 85% of the rays inliers) or the circle
comes within 4 px of the image border.
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage as ndi
from skimage import feature, io, measure

HERE = Path(__file__).resolve().parent

# Hand-picked bounding boxes (x0, y0, x1, y1), pixels, exclusive ends; row by row, left to
# right, as the coins lie in the photograph (4 rows of 6).
BOXES = [
    (22, 35, 67, 74),
    (81, 39, 120, 74),
    (132, 28, 179, 74),
    (192, 30, 240, 73),
    (255, 34, 297, 72),
    (305, 16, 365, 72),
    (25, 104, 67, 145),
    (84, 108, 122, 145),
    (134, 110, 173, 145),
    (186, 105, 226, 144),
    (245, 95, 296, 144),
    (317, 106, 356, 145),
    (26, 179, 63, 217),
    (80, 175, 124, 217),
    (135, 179, 174, 217),
    (189, 170, 237, 217),
    (251, 172, 297, 217),
    (315, 156, 380, 218),
    (18, 233, 75, 288),
    (93, 245, 136, 287),
    (144, 236, 201, 288),
    (220, 240, 269, 288),
    (276, 239, 326, 289),
    (336, 248, 382, 289),
]

N_RAYS = 720
RANSAC_THRESHOLD = 1.0
MAX_RMS = 1.0
MIN_INLIERS = 0.85
BORDER_GAP = 4.0


def fit_circle(points, rng):
    """RANSAC then least squares on the inliers. Returns (xc, yc, r, inlier mask)."""
    model, inliers = measure.ransac(
        points,
        measure.CircleModel,
        min_samples=3,
        residual_threshold=RANSAC_THRESHOLD,
        max_trials=2000,
        rng=rng,
    )
    (xc, yc), r = circle(points[inliers])
    return xc, yc, r, inliers


def circle(points):
    """Total least-squares circle through points: ((xc, yc), r)."""
    m = measure.CircleModel.from_estimate(points)
    if not m:
        raise RuntimeError(f"circle fit failed: {m}")
    return tuple(m.center), float(m.radius)


def ray_edges(smooth, center, r, lo, hi):
    """Sub-pixel bright-to-dark edge along each ray; returns points (x, y) and their angles."""
    xc, yc = center
    radii = np.arange(lo * r, hi * r, 0.1)
    pts, angles = [], []
    for t in np.linspace(0, 2 * math.pi, N_RAYS, endpoint=False):
        xs = xc + radii * math.cos(t)
        ys = yc + radii * math.sin(t)
        prof = ndi.map_coordinates(smooth, [ys, xs], order=1, mode="nearest")
        step = -np.gradient(prof)  # positive where it goes bright to dark outward
        i = int(np.argmax(step))
        if i == 0 or i == len(step) - 1 or step[i] <= 0:
            continue
        a, b, c = step[i - 1], step[i], step[i + 1]
        den = a - 2 * b + c
        off = 0.5 * (a - c) / den if den != 0 else 0.0
        rr = radii[i] + 0.1 * off
        pts.append((xc + rr * math.cos(t), yc + rr * math.sin(t)))
        angles.append(t)
    return np.array(pts), np.array(angles)


def method_a(smooth, box, rng):
    x0, y0, x1, y1 = box
    center = ((x0 + x1 - 1) / 2, (y0 + y1 - 1) / 2)
    r = ((x1 - x0) + (y1 - y0)) / 4
    window = (0.75, 1.25)
    for _ in range(3):
        pts, angles = ray_edges(smooth, center, r, *window)
        xc, yc, r, inl = fit_circle(pts, rng)
        center = (xc, yc)
        window = (0.85, 1.15)
    res = np.hypot(pts[:, 0] - xc, pts[:, 1] - yc) - r
    return {
        "center": (xc, yc),
        "radius": r,
        "points": pts,
        "angles": angles,
        "inliers": inl,
        "rms": float(np.sqrt(np.mean(res[inl] ** 2))),
        "rms_all": float(np.sqrt(np.mean(res**2))),
        "inlier_fraction": float(inl.mean()),
    }


def method_b(edges, gy, gx, a, rng):
    (xc, yc), r = a["center"], a["radius"]
    ys, xs = np.nonzero(edges)
    dx, dy = xs - xc, ys - yc
    d = np.hypot(dx, dy)
    near = np.abs(d - r) < 0.12 * r
    g = np.hypot(gx[ys, xs], gy[ys, xs]) + 1e-12
    # outward bright-to-dark: the gradient (towards brighter) points inward
    cos = -(gx[ys, xs] * dx + gy[ys, xs] * dy) / (g * np.maximum(d, 1e-12))
    keep = near & (cos > math.cos(math.radians(35)))
    pts = np.stack([xs[keep], ys[keep]], axis=1).astype(float)
    bx, by, br, inl = fit_circle(pts, rng)
    return {"center": (bx, by), "radius": br, "n": int(inl.sum()), "points": pts[inl]}


def half_spread(a, rng):
    pts, angles = a["points"][a["inliers"]], a["angles"][a["inliers"]]
    xc, yc = a["center"]
    worst = 0.0
    for start in (0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
        rel = (angles - start) % (2 * math.pi)
        half = pts[rel < math.pi]
        (hx, hy), _ = circle(half)
        worst = max(worst, math.hypot(hx - xc, hy - yc))
    return worst


def main():
    check = "--check" in sys.argv
    img = io.imread(HERE / "coins.png")
    assert img.ndim == 2 and img.dtype == np.uint8, (img.shape, img.dtype)
    h, w = img.shape
    f = img.astype(float)
    smooth = ndi.gaussian_filter(f, 1.0)
    edges = feature.canny(f, sigma=2.0)
    gs = ndi.gaussian_filter(f, 2.0)
    gy, gx = np.gradient(gs)

    kept, rejected, drawn = [], [], []
    for k, box in enumerate(BOXES):
        rng = np.random.default_rng(1000 + k)
        a = method_a(smooth, box, rng)
        b = method_b(edges, gy, gx, a, rng)
        (xc, yc), r = a["center"], a["radius"]
        n = int(a["inliers"].sum())
        ab = math.hypot(b["center"][0] - xc, b["center"][1] - yc)
        hs = half_spread(a, rng)
        stat = a["rms"] * math.sqrt(2 / n)
        unc = math.sqrt(ab**2 + hs**2 + stat**2)
        gap = min(xc - r, yc - r, (w - 1) - (xc + r), (h - 1) - (yc + r))
        why = []
        if a["rms"] > MAX_RMS:
            why.append(f"not round: RMS residual {a['rms']:.2f} px > {MAX_RMS}")
        if a["inlier_fraction"] < MIN_INLIERS:
            why.append(f"not round: {a['inlier_fraction']:.0%} of rays on the circle")
        if gap < BORDER_GAP:
            why.append(f"{gap:.1f} px from the image border")
        entry = {
            "coin": k,
            "center_px": [round(xc, 3), round(yc, 3)],
            "radius_px": round(r, 3),
            "uncertainty_px": round(unc, 3),
            "box": list(box),
            "rms_residual_px": round(a["rms"], 3),
            "inlier_fraction": round(a["inlier_fraction"], 3),
            "canny_center_px": [round(b["center"][0], 3), round(b["center"][1], 3)],
            "canny_radius_px": round(b["radius"], 3),
            "methods_spread_px": round(ab, 3),
            "half_rim_spread_px": round(hs, 3),
        }
        print(
            f"{k:2d} c=({xc:7.2f},{yc:7.2f}) r={r:5.2f} rms={a['rms']:.2f} "
            f"inl={a['inlier_fraction']:.2f} A-B={ab:.2f} (rB-rA={b['radius'] - r:+.2f}) "
            f"half={hs:.2f} unc={unc:.2f} gap={gap:.1f} {'; '.join(why)}"
        )
        if why:
            entry["rejected"] = "; ".join(why)
            rejected.append(entry)
        else:
            kept.append(entry)
        drawn.append((a, b, bool(why)))

    truth = {
        "image": "coins.png",
        "circles": kept,
        "rejected": rejected,
        "method": (
            "measure.py (scikit-image, independent of labrun): hand-picked box per coin; "
            "A: sub-pixel bright-to-dark edge on 720 rays (Gaussian sigma 1, parabolic peak), "
            "RANSAC CircleModel (1 px) + least squares on inliers, rays recast twice from the "
            "fitted centre; B: Canny sigma 2 edge pixels near A with outward gradient, RANSAC "
            "CircleModel. Truth = A. uncertainty_px = rss(|A-B| centre distance, worst "
            "half-rim refit shift, rms*sqrt(2/n)). Rejected: RMS residual > 1 px, < 85% ray "
            "inliers, or circle within 4 px of the border. Pixel centres at integer "
            "coordinates, x right, y down."
        ),
    }
    (HERE / "truth.json").write_text(dump(truth))
    print(f"kept {len(kept)}, rejected {len(rejected)}")

    if check:
        draw_check(img, drawn, HERE / "check.png")


def dump(truth):
    """JSON with one line per circle."""
    lines = ["{"]
    for key, value in truth.items():
        if isinstance(value, list):
            items = [f"    {json.dumps(v)}" for v in value]
            lines.append(f'  "{key}": [\n' + ",\n".join(items) + "\n  ],")
        else:
            lines.append(f'  "{key}": {json.dumps(value)},')
    lines[-1] = lines[-1].rstrip(",")
    text = "\n".join(lines) + "\n}\n"
    assert json.loads(text) == json.loads(json.dumps(truth))
    return text


def draw_check(img, drawn, path):
    from skimage.color import gray2rgb
    from skimage.draw import circle_perimeter_aa

    z = 3
    big = gray2rgb(np.kron(img, np.ones((z, z), dtype=np.uint8))).astype(float)
    for a, b, rej in drawn:
        for pts, col in ((a["points"][a["inliers"]], (0, 255, 255)),):
            for x, y in pts[::6]:
                yi, xi = int(round(y * z + 1)), int(round(x * z + 1))
                if 0 <= yi < big.shape[0] and 0 <= xi < big.shape[1]:
                    big[yi, xi] = col
        (xc, yc), r = a["center"], a["radius"]
        col = (255, 0, 0) if rej else (0, 255, 0)
        rr, cc, val = circle_perimeter_aa(
            int(round(yc * z + 1)), int(round(xc * z + 1)), int(round(r * z)), shape=big.shape[:2]
        )
        big[rr, cc] = big[rr, cc] * (1 - val[:, None]) + np.array(col) * val[:, None]
        cy, cx = int(round(yc * z + 1)), int(round(xc * z + 1))
        big[max(cy - 3, 0) : cy + 4, cx] = col
        big[cy, max(cx - 3, 0) : cx + 4] = col
    io.imsave(path, big.clip(0, 255).astype(np.uint8), check_contrast=False)


if __name__ == "__main__":
    main()
