"""Downward camera renderer: the ground plane z = 0 (NED) seen by a pinhole camera.

Pure core (numpy/OpenCV, no bus). The ground point X = (x, y, 0) projects to the pixel
u ~ K [r1 r2 t] (x, y, 1)^T with R_cw = (R_wb R_bc)^T and t = -R_cw p (the plane-induced
homography, Hartley & Zisserman eq. 8.1 with Z = 0); one ``cv2.warpPerspective`` of the
ground texture renders the frame. The texture level is chosen by altitude (one texel
<= one ground pixel footprint at the image centre) so high views do not alias, and the
tile wraps, so the ground is infinite. Then exposure gain jitter, optional Gaussian blur
and additive noise taken from a precomputed noise bank (drawing 300k normals per frame
would cost more than the warp).

Speed (tests/bench/bench_sim.py): the texel map is shifted by whole tiles so that the
frame's footprint starts inside the tile, and each level carries ``texture_margin_px``
texels of wrap-around (services/sim/ground_texture.py); when the footprint fits, the
warp reads real texels only and never takes OpenCV's per-pixel BORDER_WRAP path. Frames
that see the sky or a footprint wider than the margin use BORDER_WRAP (same pixels,
slower). The post-warp steps work in place on the warped frame.

Conventions (DESIGN.md §2): position NED [m], q_wxyz body FRD -> world NED; the camera
optical frame is x right, y down, z along the optical axis; ``q_body_cam`` rotates it
into body FRD (default: optical axis along body +z, image top towards body +x).
"""
from __future__ import annotations

import math

import msgspec
import numpy as np

from schemas.frames import quat_to_matrix
from schemas.messages import CameraInfo

#: camera -> body for a downward camera, image top = body forward: 90 deg about z.
DOWNWARD_Q_BODY_CAM = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))


class CameraRenderConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Intrinsics, mounting, ground mat and image-formation noise of the sim camera.

    fx_px, fy_px, cx_px, cy_px: pinhole intrinsics [px]; width_px, height_px [px].
    q_body_cam: rotation camera optical frame -> body FRD (w, x, y, z).
    t_body_cam_m: camera position in the body frame [m] (rendered; VO ignores it).
    texture_size_px: side of the square ground tile [texel]; texture_m_per_px: texel size [m].
    shapes_per_m2: density of synthetic features on the mat [1/m^2].
    seed: seed of the mat and of the default noise generator.
    noise_std: additive Gaussian pixel noise std [gray levels, 0..255]; each draw is
        rounded to an integer and clipped to -128..127 (a bank stored as uint8 + 128).
    blur_sigma_px: Gaussian blur std (defocus) [px], 0 = none.
    exposure_jitter: std of the multiplicative exposure gain (0.02 = 2 %).
    min_altitude_m: altitudes below this are rendered as this (camera on the ground).
    sky_gray: value of pixels whose ray misses the ground (above the horizon).
    texture_margin_px: wrap-around texels stored right of / below every pyramid level so
        that footprints up to tile + margin wide warp without border handling (speed
        only, the image is the same; memory (tile + margin)^2 bytes per level). A nadir
        640x480 footprint is < 1280 texels wide at any altitude below the top level.
    texture_cache_dir: directory keeping the drawn mat between processes ("" = none;
        services/sim/ground_texture.py; speed only, the same texels).
    """

    fx_px: float = 400.0
    fy_px: float = 400.0
    cx_px: float = 319.5
    cy_px: float = 239.5
    width_px: int = 640
    height_px: int = 480
    q_body_cam: tuple[float, float, float, float] = DOWNWARD_Q_BODY_CAM
    t_body_cam_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    texture_size_px: int = 4096
    texture_m_per_px: float = 0.0025
    shapes_per_m2: float = 60.0
    seed: int = 7
    noise_std: float = 2.0
    blur_sigma_px: float = 0.0
    exposure_jitter: float = 0.01
    min_altitude_m: float = 0.05
    sky_gray: int = 255
    texture_margin_px: int = 1536
    texture_cache_dir: str = "~/.cache/contractflight/texture"


def _k9(K: np.ndarray) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The 3x3 intrinsics row-major, as CameraInfo.k carries them."""
    k = [float(v) for v in K.ravel()]
    return (k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8])


class GroundCamera:
    """Renders (H, W) uint8 frames of the ground mat from a pose.

    ``render(position_ned_m (3,), q_wxyz (4,), rng=None)``: rng draws the noise; None uses
    the camera's own generator seeded from ``config.seed`` (deterministic sequence).
    """

    _NOISE_BANK = 4
    _NOISE_PAD = 32
    _NOISE_BIAS = 128

    def __init__(self, config: CameraRenderConfig | None = None) -> None:
        self.config = config or CameraRenderConfig()
        c = self.config
        self.K = np.array([[c.fx_px, 0.0, c.cx_px], [0.0, c.fy_px, c.cy_px], [0.0, 0.0, 1.0]])
        self.R_bc = quat_to_matrix(np.asarray(c.q_body_cam))
        self.t_bc = np.asarray(c.t_body_cam_m, dtype=float)
        from services.sim.ground_texture import texture_pyramid  # cv2 only with a camera
        self._padded = texture_pyramid(c.seed, c.texture_size_px, c.texture_m_per_px, c.shapes_per_m2,
                                       margin_px=max(c.texture_margin_px, 0), cache_dir=c.texture_cache_dir)
        #: the tiles themselves (views into the padded levels), texel (col, row)
        self.pyramid = tuple(lvl[:lvl.shape[0] - max(c.texture_margin_px, 0),
                                 :lvl.shape[1] - max(c.texture_margin_px, 0)] for lvl in self._padded)
        self.rng = np.random.default_rng(c.seed + 1)
        self._corners_px = np.array([[0, 0, 1], [c.width_px - 1, 0, 1],
                                     [0, c.height_px - 1, 1], [c.width_px - 1, c.height_px - 1, 1.0]]).T
        self._K_inv = np.linalg.inv(self.K)
        self._corner_rays = self._K_inv @ self._corners_px
        self._noise = self._make_noise_bank(np.random.default_rng(c.seed + 2))

    def _make_noise_bank(self, rng: np.random.Generator) -> np.ndarray:
        """Additive noise, rounded, as uint8 with a bias of 128 (one saturating addWeighted)."""
        c = self.config
        shape = (self._NOISE_BANK, c.height_px + self._NOISE_PAD, c.width_px + self._NOISE_PAD)
        noise = rng.normal(0.0, c.noise_std, shape)
        return np.clip(np.round(noise) + self._NOISE_BIAS, 0, 255).astype(np.uint8)

    def camera_info(self) -> CameraInfo:
        """Intrinsics and mounting of the rendered frames (ideal pinhole: rectified)."""
        c = self.config
        return CameraInfo(
            width=c.width_px, height=c.height_px, k=_k9(self.K),
            d=[], distortion_model="none", q_body_cam=c.q_body_cam,
            t_body_cam_m=c.t_body_cam_m, rectified=True, camera_id="down",
        )

    def image_from_ground(self, position_ned_m: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
        """Homography (3, 3): ground (x, y, 1) [m] -> pixel (u, v, 1), up to scale."""
        return self._image_from_ground(np.asarray(position_ned_m, dtype=float), quat_to_matrix(q_wxyz))

    def _image_from_ground(self, position_ned_m: np.ndarray, R_wb: np.ndarray) -> np.ndarray:
        p_cam = np.asarray(position_ned_m, dtype=float) + R_wb @ self.t_bc
        p_cam[2] = min(p_cam[2], -self.config.min_altitude_m)
        R_cw = (R_wb @ self.R_bc).T
        t = -R_cw @ p_cam
        return self.K @ np.column_stack((R_cw[:, 0], R_cw[:, 1], t))

    def _level_for(self, altitude_m: float) -> int:
        footprint_m = altitude_m / max(self.config.fx_px, self.config.fy_px)
        level = int(math.floor(math.log2(max(footprint_m / self.config.texture_m_per_px, 1.0))))
        return min(level, len(self.pyramid) - 1)

    def render_clean(self, position_ned_m: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
        """The noiseless frame (H, W) uint8."""
        c = self.config
        position = np.asarray(position_ned_m, dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)):
            raise ValueError(f"position_ned_m must be 3 finite values, got {position_ned_m!r}")
        q = np.asarray(q_wxyz, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-6:
            raise ValueError(f"q_wxyz must be a non-zero finite quaternion, got {q_wxyz!r}")
        R_wb = quat_to_matrix(q)
        H_ig = self._image_from_ground(position, R_wb)
        level = self._level_for(max(-position[2], c.min_altitude_m))
        s = c.texture_m_per_px * (2 ** level)
        # texel (col, row) -> ground: x north = row * s, y east = col * s
        T_gt = np.array([[0.0, s, 0.0], [s, 0.0, 0.0], [0.0, 0.0, 1.0]])
        H_ti = np.linalg.inv(H_ig @ T_gt)  # image -> texel (the map warpPerspective samples)
        R_wc = R_wb @ self.R_bc
        sky = bool(np.any((R_wc @ self._corner_rays)[2] <= 1e-3))
        img = self._warp(level, H_ti, sky)
        if sky:
            self._paint_sky(img, R_wc)
        return img

    def _warp(self, level: int, H_ti: np.ndarray, sky: bool) -> np.ndarray:
        """Warp of pyramid level ``level`` by H_ti (image -> texel), shifted by whole tiles
        so the footprint starts inside the tile; in-bounds fast path when it fits the margin."""
        import cv2  # here, not at module level: a sim without a camera never loads OpenCV
        c = self.config
        tile = self.pyramid[level]
        n_rows, n_cols = tile.shape
        src, border = tile, cv2.BORDER_WRAP
        corners = H_ti @ self._corners_px
        if not sky and np.all(corners[2] > 0):
            col, row = corners[0] / corners[2], corners[1] / corners[2]
            c0, r0 = math.floor(col.min() / n_cols) * n_cols, math.floor(row.min() / n_rows) * n_rows
            H_ti = np.array([[1.0, 0.0, -c0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]]) @ H_ti
            padded = self._padded[level]
            if col.max() - c0 + 2 < padded.shape[1] and row.max() - r0 + 2 < padded.shape[0]:
                src, border = padded, cv2.BORDER_REPLICATE
        return cv2.warpPerspective(src, H_ti, (c.width_px, c.height_px),
                                   flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=border)

    def _paint_sky(self, img: np.ndarray, R_wc: np.ndarray) -> None:
        """Pixels whose ray goes above the horizon see the sky, not a mirrored ground.

        The ray's world z is linear in the pixel: z(u, v) = a u + b v + d with
        (a, b, d) = row 2 of R_wc K^-1, so the sky is a half-plane of the image.
        """
        c = self.config
        a, b, d = (R_wc @ self._K_inv)[2]
        z = a * np.arange(c.width_px)[None, :] + (b * np.arange(c.height_px) + d)[:, None]
        img[z <= 1e-3] = c.sky_gray

    def render(self, position_ned_m: np.ndarray, q_wxyz: np.ndarray,
               rng: np.random.Generator | None = None) -> np.ndarray:
        """One frame (H, W) uint8: warp, exposure gain, blur, additive noise."""
        import cv2
        c = self.config
        rng = self.rng if rng is None else rng
        img = self.render_clean(position_ned_m, q_wxyz)
        gain = 1.0 + c.exposure_jitter * float(rng.standard_normal()) if c.exposure_jitter > 0 else 1.0
        if c.blur_sigma_px > 0:
            if gain != 1.0:
                cv2.convertScaleAbs(img, dst=img, alpha=gain, beta=0.0)
                gain = 1.0
            cv2.GaussianBlur(img, (0, 0), c.blur_sigma_px, dst=img)
        if c.noise_std > 0:
            k = int(rng.integers(0, self._NOISE_BANK))
            dy, dx = (int(v) for v in rng.integers(0, self._NOISE_PAD, 2))
            noise = self._noise[k, dy:dy + c.height_px, dx:dx + c.width_px]
            # saturate(gain * img + noise): exposure and noise in one pass
            cv2.addWeighted(img, gain, noise, 1.0, -float(self._NOISE_BIAS), dst=img)
        elif gain != 1.0:
            cv2.convertScaleAbs(img, dst=img, alpha=gain, beta=0.0)
        return img
