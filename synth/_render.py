"""Renderer: the model seen from behind through the mirror, and the film defects.

How a frame is made (docs/synth.md has the full account):

1. The model's outline points (body rings, nose, four fin boxes, base ring) and its marks
   are moved to the tunnel frame at each sub-exposure angle and projected through the
   rig's (virtual, mirrored, distorted) camera; the frame-registration jitter is applied to
   the projected pixels.
2. The body silhouette (convex hull), the fins (depth-sorted around it) and the base face
   are filled with OpenCV's anti-aliased polygon filler (4 fractional bits), inset by 0.7 px
   to undo its outward spread: edges right to ~0.05 px on average, ~0.2 px locally. They
   carry no measurement.
3. Bead marks (and bead fiducials) are drawn analytically: a surround disc of the
   opposite polarity, then the dot, each with the exact radially symmetric profile of a disc
   of the projected radius blurred by a Gaussian of ``sqrt(psf_sigma^2 + 1/12)`` px (the
   optics plus the pixel aperture), sampled at the pixel centres (pixel (i, j) is centred at
   x = i, y = j). The sampled profile's centroid is the projected centre to ~1e-4 px.
   Flat-disc marks (rig ``shape = "disc"``) are ray-traced instead: every pixel is split
   into ``supersample``^2 sub-pixels, the ray through each (the camera's exact inverse
   distortion, interpolated from a per-pixel table) is intersected with the disc's plane,
   and the sub-pixel's covered fraction comes from its distance to the disc's rim in that
   plane (only pixels a rim crosses are split: the others are wholly in or out, which the
   distances at their corners show). The coverage is averaged over the sub-exposures,
   convolved on the sub-pixel grid with the optics' point-spread function (Gaussian or
   defocus disc) and summed over each pixel's area (for a Gaussian, one separable kernel
   evaluated at the pixel centres): a foreshortened, motion-blurred, optically blurred
   ellipse integrated over the pixel, drawn by a model other than the tracker's
   blurred-disc spot.
4. Sub-exposures are averaged (motion blur), then defocus, dust, scratches, vignetting,
   flicker and grain are applied, and the frame is quantised to 8 or 16 bits.
"""

import math

import cv2
import numpy as np
from scipy.special import ndtri

from synth._defects import Defects
from synth._errors import InputError
from synth._raster import (
    AA_INSET,
    SCALE,
    SHIFT,
    bin_rows,
    blend,
    disc_covers,
    draw_scratch,
    draw_spot,
    finish_frame,
    inset_polygon,
)
from synth._scene import Appearance, ModelPoints

_SCRATCH_LIFE = 25.0  # mean number of frames a scratch lasts
_MAX_SUB = 32
_SUB_STEP_PX = 0.5  # largest mark step between sub-exposures [px] (< the spot's sigma)


def _background(width, height, appearance):
    """The tunnel wall behind the model: a smooth, fixed, non-uniform field of levels."""
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    u, v = x / (width - 1) - 0.5, y / (height - 1) - 0.5
    field = 0.55 * u - 0.35 * v + 0.25 * np.cos(2 * np.pi * (0.8 * u + 0.3 * v) + 0.7)
    field += 0.15 * np.cos(2 * np.pi * (0.4 * u - 1.1 * v) + 2.1)
    field = field / np.ptp(field)
    return (appearance.background + appearance.background_gradient * field).astype(np.float32)


def _vignette(width, height):
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    return (((x - cx) ** 2 + (y - cy) ** 2) / (cx**2 + cy**2)).astype(np.float32)


def jitter_matrix(width, height, dx, dy, rotation):
    """The registration error as a 2x3 affine map of recorded pixel coordinates.

    Parameters
    ----------
    width, height : int
        Image size [px].
    dx, dy : float
        Shift [px].
    rotation : float
        Rotation about the image centre ((width - 1) / 2, (height - 1) / 2) [rad].

    Returns
    -------
    ndarray of shape (2, 3)
        ``p' = A[:, :2] p + A[:, 2]``.
    """
    c, s = math.cos(rotation), math.sin(rotation)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    rot = np.array([[c, -s], [s, c]])
    offset = np.array([cx, cy]) - rot @ np.array([cx, cy]) + np.array([dx, dy])
    return np.column_stack([rot, offset])


def _apply_affine(affine, pixels):
    return pixels @ affine[:, :2].T + affine[:, 2]


def check_appearance(geometry, appearance):
    """Raise InputError if the appearance asks for what the rig's marks cannot take."""
    marks = geometry.model_marks + geometry.fiducials
    if appearance.psf != "gaussian" and any(m.shape != "disc" for m in marks):
        raise InputError(
            f"appearance psf {appearance.psf!r}: bead marks take the Gaussian PSF only;"
            ' make every mark a flat disc (shape = "disc" in rig.toml, or stabfit synth'
            " --marks disc)"
        )


class Renderer:
    """Draws frames of a rig's model at given angles.

    Parameters
    ----------
    geometry : tracking RigGeometry
        Camera, gimbal, marks and fiducials.
    shape : ModelShape
        The model's dimensions.
    appearance : Appearance, optional
        Grey levels and optical blur.
    defects : Defects, optional
        Film defects (magnitudes; 0 = off).
    bit_depth : {8, 16}
        Output quantisation.
    """

    def __init__(self, geometry, shape, appearance=None, defects=None, bit_depth=8):
        if bit_depth not in (8, 16):
            raise InputError(f"bit depth: expected 8 or 16, got {bit_depth!r}")
        self.geometry = geometry
        self.shape = shape
        self.appearance = appearance if appearance is not None else Appearance()
        self.defects = defects if defects is not None else Defects()
        self.bit_depth = bit_depth
        cam = geometry.camera
        self.width, self.height = cam.width, cam.height
        self._points = ModelPoints(shape)
        self._background = _background(self.width, self.height, self.appearance)
        self._r2 = _vignette(self.width, self.height)
        self._table = ndtri((np.arange(65536) + 0.5) / 65536).astype(np.float32)
        self._sigma = math.sqrt(self.appearance.psf_sigma**2 + 1.0 / 12.0)
        self._mark_radius = np.array([m.radius for m in geometry.model_marks])
        self._all_B = np.concatenate([self._points.points, geometry.marks_B])
        self._camera_T = cam.position_T
        self._mark_light = np.array([m.polarity == "light" for m in geometry.model_marks])
        fid_T = geometry.fiducials_T
        self._fid_px = cam.project(fid_T) if len(fid_T) else np.zeros((0, 2))
        self._fid_radius_px = (
            cam.pixel_radius(fid_T, [m.radius for m in geometry.fiducials])
            if len(fid_T)
            else np.zeros(0)
        )
        self._fid_light = np.array([m.polarity == "light" for m in geometry.fiducials])
        self._mark_disc = np.array([m.shape == "disc" for m in geometry.model_marks])
        self._fid_disc = np.array([m.shape == "disc" for m in geometry.fiducials], dtype=bool)
        self._normals_B = np.array([m.normal for m in geometry.model_marks])
        self._fid_normals = np.array([m.normal for m in geometry.fiducials]).reshape(-1, 3)
        check_appearance(geometry, self.appearance)
        self._rays = None
        self._psf_kernel = None
        self._scratches = []
        self._dtype = np.uint8 if bit_depth == 8 else np.uint16
        self._full_scale = 255.0 if bit_depth == 8 else 65535.0

    # ------------------------------------------------------------------ geometry

    def mark_pixels(self, alpha, beta, affine=None):
        """Mark centres and radii in the recorded image.

        Parameters
        ----------
        alpha, beta : float
            Incidence [rad].
        affine : ndarray of shape (2, 3), optional
            Registration jitter (:func:`jitter_matrix`).

        Returns
        -------
        centres : ndarray of shape (M, 2)
            [px]
        radii : ndarray of shape (M,)
            [px]
        """
        g = self.geometry
        pts = g.mark_positions_T(alpha, beta)
        centres = g.camera.project(pts)
        radii = g.camera.pixel_radius(pts, self._mark_radius)
        if affine is not None:
            centres = _apply_affine(affine, centres)
        return centres, radii

    def fiducial_pixels(self, affine=None):
        """Fiducial centres (F, 2) and radii (F,) in the recorded image [px]."""
        if affine is None:
            return self._fid_px.copy(), self._fid_radius_px.copy()
        return _apply_affine(affine, self._fid_px), self._fid_radius_px.copy()

    def margin_px(self):
        """Distance a mark centre must keep from the frame edge, per mark radius [px/px]."""
        return max(self.appearance.surround_ratio, 1.0)

    def _psf_reach(self):
        """How far the optics spread a mark's edge [px]."""
        ap = self.appearance
        return 4.0 * ap.psf_sigma if ap.psf == "gaussian" else ap.psf_radius

    # ------------------------------------------------------------------ flat discs

    def _ray_table(self):
        """Normalised rays (x/z, y/z) through every (un-jittered) recorded pixel, (H, W, 2).

        The camera's iterated inverse distortion at the pixel centres; between them the
        rays are interpolated bilinearly (the distortion's curvature makes that ~3e-5 px
        wrong, a smooth error far below the marks' localisation).
        """
        if self._rays is None:
            y, x = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
            rays = self.geometry.camera.normalized(np.column_stack([x.ravel(), y.ravel()]))
            self._rays = np.ascontiguousarray(rays.reshape(self.height, self.width, 2))
        return self._rays

    def _psf_pixels(self, cover):
        """A sub-pixel coverage grid convolved with the point-spread function, per pixel.

        The convolution followed by the mean over each pixel's sub-pixels. For a Gaussian
        both are one separable kernel (the sampled Gaussian convolved with the pixel's box
        of ``supersample`` sub-pixels), evaluated at the pixel centres only: the same sums
        as blurring every sub-pixel and averaging, ~10x fewer operations.
        """
        ap = self.appearance
        sub = ap.supersample
        ny, nx = cover.shape[0] // sub, cover.shape[1] // sub
        if ap.psf == "gaussian" and ap.psf_sigma > 0:
            if self._psf_kernel is None:
                sigma = ap.psf_sigma * sub
                # OpenCV's own choice of Gaussian kernel for float images (4 sigma each side)
                gauss = cv2.getGaussianKernel(int(round(sigma * 8 + 1)) | 1, sigma, cv2.CV_64F)
                self._psf_kernel = np.convolve(gauss.ravel(), np.full(sub, 1.0 / sub))
            kernel = self._psf_kernel
            lead = sub - 1 + (len(kernel) - sub) // 2
            rows = bin_rows(cover, kernel, sub, lead)
            return np.ascontiguousarray(bin_rows(rows.T.copy(), kernel, sub, lead).T)
        return self._apply_psf(cover).reshape(ny, sub, nx, sub).mean(axis=(1, 3))

    def _apply_psf(self, cover):
        """Convolve a sub-pixel coverage grid with the optics' point-spread function."""
        ap = self.appearance
        sub = ap.supersample
        if ap.psf == "gaussian":
            if ap.psf_sigma <= 0:
                return cover
            return cv2.GaussianBlur(
                cover, (0, 0), ap.psf_sigma * sub, borderType=cv2.BORDER_CONSTANT
            )
        if self._psf_kernel is None:
            # a uniform disc, anti-aliased at its rim, on the sub-pixel grid
            reach = ap.psf_radius * sub
            half = int(math.ceil(reach + 1))
            yy, xx = np.mgrid[-half : half + 1, -half : half + 1]
            kernel = np.clip(reach + 0.5 - np.hypot(xx, yy), 0.0, 1.0)
            self._psf_kernel = kernel / kernel.sum()
        return cv2.filter2D(cover, -1, self._psf_kernel, borderType=cv2.BORDER_CONSTANT)

    def _draw_discs(self, frame, centres_T, normals_T, radii, light, affine):
        """Ray-trace flat-disc marks, averaged over sub-exposures, into ``frame``.

        Parameters
        ----------
        frame : ndarray (H, W) float32, modified in place
        centres_T, normals_T : ndarray of shape (n_sub, K, 3)
            Disc centres [length] and unit normals in T at each sub-exposure.
        radii : ndarray of shape (K,) [length]
        light : ndarray of shape (K,) of bool
        affine : ndarray of shape (2, 3) or None
            Registration jitter.
        """
        ap = self.appearance
        cam = self.geometry.camera
        sub = ap.supersample
        n_sub, k_marks = centres_T.shape[:2]
        rays = self._ray_table()
        if affine is None:
            ainv = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        else:
            ainv = cv2.invertAffineTransform(affine)
        rot = cam.rotation
        c_cam = centres_T @ rot.T + cam.tvec
        n_cam = normals_T @ rot.T
        px = cam.project(centres_T.reshape(-1, 3)).reshape(n_sub, k_marks, 2)
        if affine is not None:
            px = _apply_affine(affine, px)
        ratio = ap.surround_ratio
        for k in range(k_marks):
            r_px = float(np.max(cam.focal_length * radii[k] / c_cam[:, k, 2]))
            reach = r_px * max(ratio, 1.0) + self._psf_reach() + 2.0
            x0 = int(math.floor(px[:, k, 0].min() - reach))
            y0 = int(math.floor(px[:, k, 1].min() - reach))
            x1 = int(math.ceil(px[:, k, 0].max() + reach))
            y1 = int(math.ceil(px[:, k, 1].max() + reach))
            nx, ny = x1 - x0 + 1, y1 - y0 + 1
            disc_radii = np.array([radii[k], radii[k] * ratio] if ratio > 0 else [radii[k]])
            covers = np.zeros((len(disc_radii), ny * sub, nx * sub))
            for q in range(n_sub):
                disc_covers(
                    x0, y0, sub, rays, ainv, c_cam[q, k], n_cam[q, k], disc_radii, 1.0 / n_sub,
                    covers,
                )  # fmt: skip
            dot = covers[0]
            surround = covers[1] if ratio > 0 else None
            level, other = (
                (ap.mark_light, ap.mark_dark) if light[k] else (ap.mark_dark, ap.mark_light)
            )
            if surround is not None:
                cover = self._psf_pixels(surround)
                blend(frame, x0, y0, cover.astype(np.float32), other)
            cover = self._psf_pixels(dot)
            blend(frame, x0, y0, cover.astype(np.float32), level)

    def _draw_model_discs(self, frame, alphas, betas, affine):
        if not self._mark_disc.any():
            return
        g = self.geometry
        rotation = g.body_to_tunnel(alphas, betas)  # (n, 3, 3)
        pick = self._mark_disc
        centres = np.einsum("nij,mj->nmi", rotation, g.marks_B[pick]) + g.pivot
        normals = np.einsum("nij,mj->nmi", rotation, self._normals_B[pick])
        self._draw_discs(
            frame, centres, normals, self._mark_radius[pick], self._mark_light[pick], affine
        )

    # ------------------------------------------------------------------ drawing

    def _project_model(self, alpha, beta, affine):
        """Project outline points and marks at one instant.

        Returns pixels of the outline points, their depths, whether the base faces the
        camera, and the marks' pixel centres and radii.
        """
        g = self.geometry
        cam = g.camera
        rotation = g.body_to_tunnel(alpha, beta)
        n = len(self._points.points)
        pts_T = self._all_B @ rotation.T + g.pivot
        px = cam.project(pts_T)
        depth = pts_T @ cam.rotation[2] + cam.tvec[2]
        if affine is not None:
            px = _apply_affine(affine, px)
        base_centre = self._points.base_centre @ rotation.T + g.pivot
        facing = float(-rotation[:, 0] @ (self._camera_T - base_centre)) > 0
        radii = cam.focal_length * self._mark_radius / depth[n:]
        return px[:n], depth[:n], facing, px[n:], radii

    def _draw_model(self, roi, ox, oy, alpha, beta, affine, bg_u8):
        """One sub-exposure of the model into the float ROI ``roi`` (pixel [0,0] at (ox, oy))."""
        ap = self.appearance
        px, depth, facing, centres, radii = self._project_model(alpha, beta, affine)
        local = (px - [ox, oy]).astype(np.float32)
        canvas = bg_u8.copy()
        p = self._points
        axis_depth = depth[p.axis]
        fin_depth = [float(depth[s].mean()) for s in p.fins]
        order = sorted(range(4), key=lambda k: -fin_depth[k])
        far = [p.fins[k] for k in order if fin_depth[k] > axis_depth]
        near = [p.fins[k] for k in order if fin_depth[k] <= axis_depth]
        fin_level = int(round(ap.fin * 255))

        def fill(points, level, hull=True):
            if hull:
                points = cv2.convexHull(points.reshape(-1, 1, 2)).reshape(-1, 2)
            fixed = np.round(inset_polygon(points, AA_INSET) * SCALE).astype(np.int32)
            cv2.fillConvexPoly(canvas, fixed, level, lineType=cv2.LINE_AA, shift=SHIFT)

        for s in far:
            fill(local[s], fin_level)
        fill(local[p.body], int(round(ap.body * 255)))
        for s in near:
            fill(local[s], fin_level)
        if facing:
            fill(local[p.base], int(round(ap.base * 255)), hull=False)
        # Only the change is quantised: untouched background keeps its full precision.
        roi += (canvas.astype(np.float32) - bg_u8) * np.float32(1.0 / 255.0)
        bead = ~self._mark_disc
        if bead.any():
            self._draw_marks(roi, ox, oy, centres[bead], radii[bead], self._mark_light[bead])

    def _draw_marks(self, img, ox, oy, centres, radii, light):
        ap = self.appearance
        for (cx, cy), r, is_light in zip(centres, radii, light, strict=True):
            dot, surround = (
                (ap.mark_light, ap.mark_dark) if is_light else (ap.mark_dark, ap.mark_light)
            )
            if ap.surround_ratio > 0:
                draw_spot(img, ox, oy, cx, cy, r * ap.surround_ratio, self._sigma, surround)
            draw_spot(img, ox, oy, cx, cy, r, self._sigma, dot)

    def _model_box(self, alphas, betas, affine):
        lo = np.array([np.inf, np.inf])
        hi = -lo
        n = len(alphas)
        for k in sorted({0, n // 2, n - 1}):
            px, _, _, centres, radii = self._project_model(alphas[k], betas[k], affine)
            reach = radii[:, None] * self.margin_px() + 5 * self._sigma + self._psf_reach() + 2
            lo = np.minimum(lo, np.minimum(px.min(0), (centres - reach).min(0)))
            hi = np.maximum(hi, np.maximum(px.max(0), (centres + reach).max(0)))
        # Sub-exposures between the ends and the middle deviate by far less than a pixel.
        pad = 4
        x0 = int(max(math.floor(lo[0] - pad), 0))
        y0 = int(max(math.floor(lo[1] - pad), 0))
        x1 = int(min(math.ceil(hi[0] + pad) + 1, self.width))
        y1 = int(min(math.ceil(hi[1] + pad) + 1, self.height))
        return x0, y0, x1, y1

    def render(self, alphas, betas, affine=None):
        """An ideal (noise-free, unquantised) frame averaged over sub-exposures.

        Parameters
        ----------
        alphas, betas : array_like of shape (n,)
            Angles at the n sub-exposure instants [rad] (one entry: no motion blur).
        affine : ndarray of shape (2, 3), optional
            Registration jitter applied to the whole frame.

        Returns
        -------
        ndarray of shape (height, width), float32
            Levels, full scale = 1.
        """
        alphas = np.atleast_1d(np.asarray(alphas, dtype=float))
        betas = np.atleast_1d(np.asarray(betas, dtype=float))
        if affine is None:
            frame = self._background.copy()
        else:
            frame = cv2.warpAffine(
                self._background,
                affine,
                (self.width, self.height),
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REFLECT,
            )
        fid_c, fid_r = self.fiducial_pixels(affine)
        bead = ~self._fid_disc
        if bead.any():
            self._draw_marks(frame, 0, 0, fid_c[bead], fid_r[bead], self._fid_light[bead])
        if self._fid_disc.any():
            pick = self._fid_disc
            self._draw_discs(
                frame,
                self.geometry.fiducials_T[pick][None],
                self._fid_normals[pick][None],
                np.array([m.radius for m in self.geometry.fiducials])[pick],
                self._fid_light[pick],
                affine,
            )
        x0, y0, x1, y1 = self._model_box(alphas, betas, affine)
        if x1 <= x0 or y1 <= y0:
            self._draw_model_discs(frame, alphas, betas, affine)
            return frame
        bg = frame[y0:y1, x0:x1]
        bg_u8 = np.clip(np.rint(bg * 255.0), 0, 255).astype(np.uint8)
        n = len(alphas)
        if n == 1:
            roi = bg.copy()
            self._draw_model(roi, x0, y0, alphas[0], betas[0], affine, bg_u8)
        else:
            roi = np.zeros_like(bg)
            sub = np.empty_like(bg)
            for a, b in zip(alphas, betas, strict=True):
                sub[...] = bg
                self._draw_model(sub, x0, y0, a, b, affine, bg_u8)
                roi += sub
            roi *= np.float32(1.0 / n)
        frame[y0:y1, x0:x1] = roi
        # flat discs after the model's sub-exposures are averaged: their coverage is averaged
        # over the same instants and blurred once (exact where the paint's background is
        # locally uniform)
        self._draw_model_discs(frame, alphas, betas, affine)
        return frame

    def sub_exposures(self, alpha_start, beta_start, alpha_end, beta_end):
        """Number of sub-exposures that keeps each step of every mark <= 0.5 px."""
        if not self.defects.exposure:
            return 1
        c0, _ = self.mark_pixels(alpha_start, beta_start)
        c1, _ = self.mark_pixels(alpha_end, beta_end)
        travel = float(np.max(np.linalg.norm(c1 - c0, axis=1)))
        return int(min(max(math.ceil(travel / _SUB_STEP_PX), 1), _MAX_SUB))

    # ------------------------------------------------------------------ defects

    def draw_jitter(self, rng):
        """Draw a registration error: (dx, dy, rotation) [px, px, rad]."""
        d = self.defects
        dx, dy = rng.normal(0.0, d.jitter_shift, 2) if d.jitter_shift else (0.0, 0.0)
        rot = rng.normal(0.0, d.jitter_rotation) if d.jitter_rotation else 0.0
        return float(dx), float(dy), float(rot)

    def degrade(self, frame, rng):
        """Apply defocus, dust, scratches, vignetting, flicker and grain, and quantise.

        Parameters
        ----------
        frame : ndarray of shape (height, width), float32
            An ideal frame from :meth:`render` (modified in place).
        rng : numpy.random.Generator

        Returns
        -------
        image : ndarray of shape (height, width), uint8 or uint16
        gain : float
            The frame's flicker gain.
        """
        d = self.defects
        if d.defocus:
            cv2.GaussianBlur(frame, (0, 0), d.defocus, dst=frame, borderType=cv2.BORDER_REFLECT)
        if d.dust:
            for _ in range(rng.poisson(d.dust)):
                x, y = rng.uniform(0, self.width - 1), rng.uniform(0, self.height - 1)
                radius = rng.uniform(0.4, 2.5)
                strength = rng.uniform(0.3, 0.9)
                level = float(frame[int(y), int(x)]) * (1 - strength)
                draw_spot(frame, 0, 0, x, y, radius, 0.6, level)
        if d.scratches:
            for _ in range(rng.poisson(d.scratches)):
                self._scratches.append(
                    [
                        rng.uniform(0, self.width - 1),
                        rng.normal(0.0, 0.02),
                        rng.uniform(0.4, 1.0),
                        rng.uniform(0.2, 0.6),
                        bool(rng.random() < 0.5),
                        int(rng.geometric(1.0 / _SCRATCH_LIFE)),
                    ]
                )
            alive = []
            for s in self._scratches:
                x, slope, width, strength, light, life = s
                level = 1.0 if light else 0.0
                draw_scratch(frame, x, slope, width, strength, level, 0, self.height)
                s[0] += rng.normal(0.0, 0.3)  # the scratch wanders a little frame to frame
                s[5] -= 1
                if s[5] > 0:
                    alive.append(s)
            self._scratches = alive
        gain = 1.0 + rng.normal(0.0, d.flicker) if d.flicker else 1.0
        if d.grain:
            noise = np.frombuffer(rng.bytes(2 * frame.size), dtype=np.uint16)
        else:
            noise = np.zeros(1, dtype=np.uint16)
        out = np.empty(frame.shape, dtype=self._dtype)
        finish_frame(
            frame, self._r2, d.vignetting, gain, noise, self._table, d.grain, self._full_scale, out
        )
        return out, float(gain)

    def quantise(self, frame):
        """Quantise an ideal frame without any defect (clip to [0, 1], round)."""
        out = np.empty(frame.shape, dtype=self._dtype)
        finish_frame(
            frame,
            self._r2,
            0.0,
            1.0,
            np.zeros(1, np.uint16),
            self._table,
            0.0,
            self._full_scale,
            out,
        )
        return out
