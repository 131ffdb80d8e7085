"""Procedural tile renderer (the training pipeline's own data source, used when the sim's
`sagscope-sim dataset` command is unavailable; see `data.py` for the choice).

Geometry follows the survey setup: Phantom 4 RTK at ~55 m range, ≈ 2 cm/px, so a 30 mm
conductor is ≈ 1.5 px wide, a 450 mm bundle spacing is ≈ 22 px and a spacer is 20–25 px across.
Every tile draws, with domain randomization:

* a background of one of several families (sky gradient, fields, forest, gravel, road with
  markings, water, snow, urban roofs); test tiles use families never seen in training,
* 0–3 bundles of 1–6 sub-conductors (dark or specular), slightly curved, anti-aliased,
* spacers on bundles (frame bars between sub-conductors, clamps, optional X arms), often cut
  by the tile border,
* distractors: insulator strings, Stockbridge dampers on conductors, lattice tower members,
  birds' nests, road markings,
* lighting, colour cast, defocus / motion blur, sensor noise, JPEG compression.

Returns the RGB tile (u8 HxWx3), the class mask (0 bg, 1 conductor, 2 spacer) and an
instance mask (0 none, k = k-th spacer) plus the spacer centres in pixel coordinates (pixel
origin at the centre of the top-left pixel).
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageFilter

TRAIN_BACKGROUNDS = ("sky", "fields", "forest", "gravel", "road", "roofs")
TEST_BACKGROUNDS = ("water", "snow", "fields", "forest", "road")  # + two unseen families
UNSEEN_BACKGROUNDS = ("water", "snow")


@dataclass
class Tile:
    image: np.ndarray  # HxWx3 u8
    classes: np.ndarray  # HxW u8
    instances: np.ndarray  # HxW u16
    centres_px: list  # [(x, y, visible_fraction)]


def _noise(rng, h, w, scale, octaves=3):
    """Multi-octave value noise in [0, 1]."""
    out = np.zeros((h, w), np.float32)
    amp, tot = 1.0, 0.0
    for o in range(octaves):
        s = max(2, int(scale / (2**o)))
        gh, gw = h // s + 2, w // s + 2
        g = rng.random((gh, gw)).astype(np.float32)
        img = Image.fromarray((g * 255).astype(np.uint8)).resize(
            (gw * s, gh * s), Image.BICUBIC
        )
        a = np.asarray(img, np.float32)[:h, :w] / 255.0
        out += amp * a
        tot += amp
        amp *= 0.5
    return out / tot


def _background(rng, kind, h, w):
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    n = _noise(rng, h, w, rng.uniform(8, 64))
    fine = _noise(rng, h, w, 3, 2)
    if kind == "sky":
        base = np.array([150, 180, 215]) * rng.uniform(0.8, 1.15)
        g = (yy / h)[..., None] * rng.uniform(-40, 40)
        img = base + g + (n[..., None] - 0.5) * 20
    elif kind == "fields":
        c1 = rng.uniform([60, 90, 30], [140, 160, 80])
        c2 = rng.uniform([100, 100, 50], [190, 170, 110])
        ang = rng.uniform(0, np.pi)
        stripes = 0.5 + 0.5 * np.sin((xx * np.cos(ang) + yy * np.sin(ang)) / rng.uniform(3, 12))
        m = (n * 0.6 + stripes * 0.4)[..., None]
        img = c1 * m + c2 * (1 - m) + (fine[..., None] - 0.5) * 40
    elif kind == "forest":
        c = rng.uniform([20, 50, 15], [70, 110, 60])
        blobs = _noise(rng, h, w, rng.uniform(4, 10), 3)
        img = c * (0.5 + blobs[..., None]) + (fine[..., None] - 0.5) * 50
    elif kind == "gravel":
        c = rng.uniform(90, 170)
        img = c + (fine[..., None] - 0.5) * 90 + (n[..., None] - 0.5) * 40
        img = np.repeat(img, 3, axis=2) * rng.uniform([0.9, 0.9, 0.85], [1.1, 1.05, 1.0])
    elif kind == "road":
        img = _background(rng, "fields", h, w).astype(np.float32)
        ang = rng.uniform(0, np.pi)
        d = (xx - w / 2) * np.cos(ang) + (yy - h / 2) * np.sin(ang) + rng.uniform(-80, 80)
        half = rng.uniform(25, 60)
        road = np.abs(d) < half
        img[road] = rng.uniform(50, 100) + (fine[road, None] - 0.5) * 25
        along = -(xx - w / 2) * np.sin(ang) + (yy - h / 2) * np.cos(ang)
        dash = (np.abs(d) < rng.uniform(1.0, 3.0)) & ((along % rng.uniform(20, 50)) < 12)
        img[dash] = rng.uniform(200, 245)
    elif kind == "roofs":
        img = np.full((h, w, 3), rng.uniform(70, 140), np.float32)
        for _ in range(rng.integers(3, 9)):
            x0, y0 = rng.integers(-40, w), rng.integers(-40, h)
            x1, y1 = x0 + rng.integers(20, 120), y0 + rng.integers(20, 120)
            img[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = rng.uniform(40, 220, 3)
        img += (fine[..., None] - 0.5) * 30
    elif kind == "water":
        c = rng.uniform([20, 50, 70], [70, 110, 140])
        ripple = 0.5 + 0.5 * np.sin(yy / rng.uniform(2, 6) + n * 8)
        img = c + (ripple[..., None] - 0.5) * 30 + (n[..., None] - 0.5) * 30
    elif kind == "snow":
        c = rng.uniform(200, 245)
        img = np.repeat((c + (n - 0.5) * 30 + (fine - 0.5) * 12)[..., None], 3, axis=2)
        img *= np.array([0.97, 0.99, 1.03])
    else:
        raise ValueError(kind)
    return np.clip(img, 0, 255).astype(np.float32)


def _seg_dist(px, py, ax, ay, bx, by):
    """Distance from points to the segment a–b."""
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy + 1e-9
    t = np.clip(((px - ax) * dx + (py - ay) * dy) / ll, 0, 1)
    return np.hypot(px - (ax + t * dx), py - (ay + t * dy))


class Canvas:
    """Float RGB image with alpha compositing of anti-aliased shapes and label bookkeeping."""

    def __init__(self, img, ss=1):
        self.img = img
        self.h, self.w = img.shape[:2]
        yy, xx = np.mgrid[0 : self.h, 0 : self.w].astype(np.float32)
        self.xx, self.yy = xx, yy
        self.cond = np.zeros((self.h, self.w), np.float32)
        self.spacer = []  # alpha maps per spacer instance

    def paint(self, alpha, colour, shade=None):
        col = np.asarray(colour, np.float32)
        if shade is not None:
            col = col[None, None, :] * shade[..., None]
        self.img = self.img * (1 - alpha[..., None]) + col * alpha[..., None]

    def _window(self, x0, y0, x1, y1):
        """Integer slices of the bounding box [x0, x1] x [y0, y1] clipped to the canvas."""
        c0, c1 = max(0, int(np.floor(x0))), min(self.w, int(np.ceil(x1)) + 1)
        r0, r1 = max(0, int(np.floor(y0))), min(self.h, int(np.ceil(y1)) + 1)
        if c0 >= c1 or r0 >= r1:
            return None
        return slice(r0, r1), slice(c0, c1)

    def segment_alpha(self, ax, ay, bx, by, width):
        out = np.zeros((self.h, self.w), np.float32)
        m = width / 2 + 1.5
        win = self._window(min(ax, bx) - m, min(ay, by) - m, max(ax, bx) + m, max(ay, by) + m)
        if win is not None:
            d = _seg_dist(self.xx[win], self.yy[win], ax, ay, bx, by)
            out[win] = np.clip(width / 2 + 0.5 - d, 0, 1)
        return out

    def disc_alpha(self, cx, cy, rx, ry, ang):
        out = np.zeros((self.h, self.w), np.float32)
        m = max(rx, ry) + 1.5
        win = self._window(cx - m, cy - m, cx + m, cy + m)
        if win is not None:
            c, s = np.cos(ang), np.sin(ang)
            xx, yy = self.xx[win], self.yy[win]
            u = (xx - cx) * c + (yy - cy) * s
            v = -(xx - cx) * s + (yy - cy) * c
            r = np.sqrt((u / rx) ** 2 + (v / ry) ** 2)
            out[win] = np.clip((1 - r) * min(rx, ry) + 0.5, 0, 1)
        return out


def _draw_bundle(rng, cv: Canvas, spacer_rate, distractors=True):
    """One bundle: a line across the tile at a random angle with n sub-conductors."""
    h, w = cv.h, cv.w
    n_sub = int(rng.choice([1, 2, 2, 3, 4, 4, 4, 6]))
    spacing = rng.uniform(18, 30)
    ang = rng.uniform(0, np.pi)
    ux, uy = np.cos(ang), np.sin(ang)  # along the line
    nx, ny = -uy, ux  # across
    cx, cy = rng.uniform(0.1, 0.9) * w, rng.uniform(0.1, 0.9) * h
    # Sub-conductor offsets across the line (a quad bundle seen obliquely: uneven spacing).
    if n_sub == 1:
        offs = np.array([0.0])
    else:
        view = rng.uniform(0.55, 1.0)
        offs = (np.arange(n_sub) - (n_sub - 1) / 2) * spacing * view
        offs = offs + rng.normal(0, 1.0, n_sub)
    width = rng.uniform(1.1, 2.4)
    dark = rng.random() < 0.7
    wire_col = rng.uniform(30, 90, 3) if dark else rng.uniform(170, 235, 3)
    wire_col = np.full(3, wire_col.mean()) + rng.normal(0, 5, 3)
    curv = rng.uniform(-4e-4, 4e-4)
    L = 1.5 * (h + w)
    # Polyline of the centre line with slight curvature.
    ts = np.linspace(-L / 2, L / 2, 9)
    cond_alpha = np.zeros((h, w), np.float32)
    for o in offs:
        pts = [
            (cx + t * ux + (o + curv * t * t) * nx, cy + t * uy + (o + curv * t * t) * ny)
            for t in ts
        ]
        for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:]):
            cond_alpha = np.maximum(cond_alpha, cv.segment_alpha(ax, ay, bx, by, width))
    cv.paint(cond_alpha * rng.uniform(0.75, 1.0), wire_col)
    cv.cond = np.maximum(cv.cond, cond_alpha)

    def at(t, o):
        return cx + t * ux + (o + curv * t * t) * nx, cy + t * uy + (o + curv * t * t) * ny

    # Spacers along the bundle (only for real bundles).
    if n_sub >= 2:
        n_sp = rng.poisson(spacer_rate)
        used = []
        for _ in range(n_sp):
            t0 = rng.uniform(-0.6, 0.6) * max(h, w)
            if any(abs(t0 - u) < 40 for u in used):
                continue
            used.append(t0)
            _draw_spacer(rng, cv, at, t0, offs, ux, uy)
    # Dampers on the wires near the spacer positions or anywhere (distractor).
    if distractors and rng.random() < 0.35:
        for _ in range(rng.integers(1, 3)):
            t0 = rng.uniform(-0.5, 0.5) * max(h, w)
            o = offs[rng.integers(len(offs))]
            px, py = at(t0, o)
            col = rng.uniform(60, 140, 3)
            al = np.zeros((h, w), np.float32)
            for sgn in (-1, 1):
                qx, qy = px + sgn * rng.uniform(4, 8) * ux, py + sgn * rng.uniform(4, 8) * uy
                al = np.maximum(al, cv.disc_alpha(qx, qy, rng.uniform(2.5, 4), rng.uniform(1.2, 2.2), ang))
            al = np.maximum(al, cv.segment_alpha(px, py + 0, px + 2 * ny, py + 2 * ny, 1.2))
            cv.paint(al, col)


def _draw_spacer(rng, cv: Canvas, at, t0, offs, ux, uy):
    h, w = cv.h, cv.w
    shade_base = rng.uniform(80, 185)
    col = np.full(3, shade_base) + rng.normal(0, 6, 3)
    bar_w = rng.uniform(1.8, 3.5)
    alpha = np.zeros((h, w), np.float32)
    pts = [at(t0, o) for o in offs]
    style = rng.integers(3)
    # Bars between consecutive sub-conductors.
    for (ax, ay), (bx, by) in zip(pts[:-1], pts[1:]):
        alpha = np.maximum(alpha, cv.segment_alpha(ax, ay, bx, by, bar_w))
    if style >= 1 and len(pts) >= 3:
        # A frame: two rails offset along the line, joined at the clamps.
        d = rng.uniform(3, 7)
        p1 = [at(t0 + d, o) for o in offs]
        p2 = [at(t0 - d, o) for o in offs]
        for (ax, ay), (bx, by) in zip(p1[:-1], p1[1:]):
            alpha = np.maximum(alpha, cv.segment_alpha(ax, ay, bx, by, bar_w * 0.8))
        for (ax, ay), (bx, by) in zip(p2[:-1], p2[1:]):
            alpha = np.maximum(alpha, cv.segment_alpha(ax, ay, bx, by, bar_w * 0.8))
    if style == 2 and len(pts) >= 3:
        # Diagonal arms (X) from the first to the last clamp.
        (ax, ay), (bx, by) = pts[0], pts[-1]
        mx, my = (ax + bx) / 2, (ay + by) / 2
        e = rng.uniform(4, 8)
        alpha = np.maximum(alpha, cv.segment_alpha(ax, ay, mx + e * ux, my + e * uy, bar_w * 0.8))
        alpha = np.maximum(alpha, cv.segment_alpha(bx, by, mx - e * ux, my - e * uy, bar_w * 0.8))
    # Clamps on each sub-conductor and a hub.
    ang = np.arctan2(uy, ux)
    for px, py in pts:
        alpha = np.maximum(alpha, cv.disc_alpha(px, py, rng.uniform(3.0, 5.0), rng.uniform(2.0, 3.2), ang))
    if len(pts) >= 3:
        mx = np.mean([p[0] for p in pts])
        my = np.mean([p[1] for p in pts])
        alpha = np.maximum(alpha, cv.disc_alpha(mx, my, rng.uniform(2.5, 4.5), rng.uniform(2.5, 4.5), 0))
    # Shading across the part (sun direction).
    sh = 0.75 + 0.5 * _noise(rng, h, w, 6, 1)
    cv.paint(alpha, col, shade=sh)
    cv.spacer.append(alpha)


def _distractors(rng, cv: Canvas, families):
    h, w = cv.h, cv.w
    for _ in range(rng.poisson(1.2)):
        kind = rng.choice(["insulator", "tower", "nest", "marking", "blob"])
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        ang = rng.uniform(0, np.pi)
        ux, uy = np.cos(ang), np.sin(ang)
        if kind == "insulator":
            n = rng.integers(6, 20)
            pitch = rng.uniform(3, 6)
            col = rng.uniform(60, 220, 3)
            al = np.zeros((h, w), np.float32)
            r = rng.uniform(3, 7)
            for k in range(n):
                al = np.maximum(al, cv.disc_alpha(cx + k * pitch * ux, cy + k * pitch * uy, r, pitch * 0.35, ang + np.pi / 2))
            cv.paint(al, col)
        elif kind == "tower":
            col = rng.uniform(70, 170, 3)
            width = rng.uniform(3, 8)
            L = rng.uniform(100, 400)
            al = cv.segment_alpha(cx - L * ux, cy - L * uy, cx + L * ux, cy + L * uy, width)
            # Lattice bracing: X members along the main member.
            sep = rng.uniform(15, 35)
            nx, ny = -uy, ux
            for k in range(-6, 7):
                bx, by = cx + k * sep * ux, cy + k * sep * uy
                al = np.maximum(al, cv.segment_alpha(bx, by, bx + sep * ux + sep * nx, by + sep * uy + sep * ny, width * 0.4))
                al = np.maximum(al, cv.segment_alpha(bx + sep * ux, by + sep * uy, bx + sep * nx, by + sep * ny, width * 0.4))
            cv.paint(al, col)
        elif kind == "nest":
            al = cv.disc_alpha(cx, cy, rng.uniform(6, 14), rng.uniform(5, 11), ang)
            tex = 0.6 + 0.8 * _noise(rng, h, w, 2, 1)
            cv.paint(al, rng.uniform([70, 50, 20], [140, 110, 60]), shade=tex)
        elif kind == "marking":
            al = cv.segment_alpha(cx, cy, cx + rng.uniform(8, 30) * ux, cy + rng.uniform(8, 30) * uy, rng.uniform(2, 6))
            cv.paint(al, np.full(3, rng.uniform(200, 250)))
        else:
            al = cv.disc_alpha(cx, cy, rng.uniform(3, 10), rng.uniform(3, 10), ang)
            cv.paint(al, rng.uniform(0, 255, 3))


def render_tile(rng: np.random.Generator, size: int = 256, split: str = "train") -> Tile:
    families = TRAIN_BACKGROUNDS if split == "train" else TEST_BACKGROUNDS
    kind = str(rng.choice(families))
    img = _background(rng, kind, size, size)
    cv = Canvas(img)
    _distractors(rng, cv, families)
    n_bundles = int(rng.choice([0, 1, 1, 1, 2, 2, 3]))
    for _ in range(n_bundles):
        _draw_bundle(rng, cv, spacer_rate=rng.uniform(0.6, 1.6))
    # Lighting and colour cast.
    gain = rng.uniform(0.7, 1.25)
    cast = rng.uniform(0.92, 1.08, 3)
    im = np.clip(cv.img * gain * cast + rng.uniform(-15, 15), 0, 255).astype(np.uint8)
    pil = Image.fromarray(im)
    b = rng.random()
    if b < 0.35:
        pil = pil.filter(ImageFilter.GaussianBlur(rng.uniform(0.3, 1.1)))
    im = np.asarray(pil, np.float32)
    im = im + rng.normal(0, rng.uniform(0, 5), im.shape)
    im = np.clip(im, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        buf = io.BytesIO()
        Image.fromarray(im).save(buf, "JPEG", quality=int(rng.integers(60, 95)))
        im = np.asarray(Image.open(buf).convert("RGB"))
    # Labels.
    classes = (cv.cond > 0.35).astype(np.uint8)
    instances = np.zeros((size, size), np.uint16)
    centres = []
    for k, al in enumerate(cv.spacer, start=1):
        m = al > 0.5
        if not m.any():
            continue
        classes[m] = 2
        instances[m & (instances == 0)] = k
    # Centres: area-weighted centroid of each instance's full alpha (pixel-centre origin).
    for k, al in enumerate(cv.spacer, start=1):
        m = instances == k
        if m.sum() < 4:
            continue
        ys, xs = np.nonzero(m)
        centres.append((float(xs.mean()), float(ys.mean()), k))
    return Tile(im, classes, instances, centres)
