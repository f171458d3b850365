"""B-mode image formation for the curvilinear probe.

Pipeline per frame (all in the scanner's polar grid: scan line ``k`` x display range sample):

1. **Scatterers.** Diffuse media (water particles, gel, plate material) are fields of many
   sub-resolution scatterers: per grid cell a circular complex Gaussian amplitude (the sum of
   many random phasors) scaled by the medium's backscatter. Specular surfaces, wires,
   bubbles and artefacts are deposited as coherent point contributions at their *displayed*
   range ``rho' = R + (c0/c)(rho - R)`` along each scan line.
2. **Elevation beam.** Each scan line is integrated over ``elevation_samples`` offsets across
   the elevation beam (Gaussian profile whose width follows the lens focus), so an obliquely
   met plane returns echoes from a range of depths: a thicker, shifted line.
3. **PSF.** The grid is convolved with the lateral PSF (constant angular width, so its width
   in mm grows with range) and the axial pulse envelope (widening with depth).
4. **Attenuation, TGC, noise.** Round-trip attenuation of the medium, the operator's TGC
   ramp, and receiver noise added before the TGC amplifier.
5. **Envelope -> log compression -> scan conversion** to the 640x480 display.

The pre-log envelope is exposed (:attr:`FrameResult.envelope`) so its speckle statistics
can be checked: a Rayleigh envelope has mean/std = sqrt(pi/2)/sqrt(2 - pi/2) = 1.913.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from planecal.geometry import invert_rigid
from planecal.simulate.probe import ProbeModel
from planecal.simulate.scene import Scene

__all__ = ["UltrasoundSimulator", "FrameResult"]

_FWHM = 2.0 * np.sqrt(2.0 * np.log(2.0))


@dataclass
class FrameResult:
    """One simulated frame.

    Attributes
    ----------
    bmode : ndarray (H, W) uint8
        The displayed image (zero outside the fan).
    envelope : ndarray (n_beams, n_samples) float32
        Pre-log envelope in the polar grid (after TGC), scan line x display range.
    first_hit : ndarray (n_beams,)
        Display range (mm from the apex) of the first surface on each line (inf if none).
    hit_kind : list of str
        What each line hits first ("plane:<k>", "glass_floor", "tank_wall", "" ...).
    structures : list of str
        The spurious structures present (bubble_ringdown, reverberation, second_surface, ...).
    """

    bmode: np.ndarray
    envelope: np.ndarray
    first_hit: np.ndarray
    hit_kind: list
    structures: list = field(default_factory=list)


class UltrasoundSimulator:
    """Forms B-mode frames for one probe model and configuration."""

    def __init__(self, model: ProbeModel, cfg: dict):
        self.m, self.cfg = model, cfg
        sc, bm = cfg["scanner"], cfg["beam"]
        self.nb = int(sc["n_beams"])
        self.dr = float(sc["sample_mm"])
        self.ns = int(np.ceil(model.depth / self.dr)) + 1
        self.phi = np.linspace(-model.half_angle, model.half_angle, self.nb)
        self.rho_d = model.radius + self.dr * np.arange(self.ns)  # display range of each sample
        self.f0 = float(cfg["probe"]["center_mhz"])
        dphi = self.phi[1] - self.phi[0]
        self.sigma_lat_beams = bm["lateral_fwhm_rad"] / _FWHM / dphi
        self.sig_ax = (bm["axial_fwhm_near_mm"] / _FWHM / self.dr, bm["axial_fwhm_far_mm"] / _FWHM / self.dr)
        ne = int(bm["elevation_samples"])
        self.e_std = np.linspace(-1.8, 1.8, ne)  # elevation offsets in beam sigmas
        we = np.exp(-0.5 * self.e_std**2)
        self.e_w = we / we.sum()
        # scan conversion maps (display pixel -> fractional beam, sample)
        w, h = model.image_size
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        rho, ph = model.pixel_to_display_polar(np.stack([u, v], -1))
        self.map_b = ((ph + model.half_angle) / dphi).astype(np.float32)
        self.map_s = ((rho - model.radius) / self.dr).astype(np.float32)
        self.mask = model.in_fan_polar(rho, ph)
        self._kernels()

    # ------------------------------------------------------------------ helpers
    def _kernels(self):
        def gk(sig):
            r = int(np.ceil(4 * sig))
            x = np.arange(-r, r + 1)
            k = np.exp(-0.5 * (x / sig) ** 2)
            return (k / np.sqrt((k**2).sum())).astype(np.float32)  # unit energy: speckle RMS kept
        self.k_lat = gk(self.sigma_lat_beams)
        self.k_ax = [gk(s) for s in self.sig_ax]

    def elevation_sigma(self, r):
        """Elevation beam sigma (mm) at range ``r`` from the face."""
        bm = self.cfg["beam"]
        fw = np.sqrt(bm["elevation_fwhm_focus_mm"] ** 2 + (bm["elevation_divergence"] * (r - bm["elevation_focus_mm"])) ** 2)
        return fw / _FWHM

    def elevation_sigma_slope(self, r):
        bm = self.cfg["beam"]
        a, F, w0 = bm["elevation_divergence"], bm["elevation_focus_mm"], bm["elevation_fwhm_focus_mm"]
        fw = np.sqrt(w0**2 + (a * (r - F)) ** 2)
        return a * a * (r - F) / fw / _FWHM

    def _deposit(self, grid, beam_idx, rho_disp, amp):
        """Add complex amplitudes at (beam, display range) with linear interpolation in range
        (one deposit: :meth:`_flush` of a list of one)."""
        self._flush(grid, [(np.asarray(beam_idx), np.asarray(rho_disp), np.asarray(amp))])

    def _flush(self, grid, pending: list) -> None:
        """Make the deposits of ``pending`` in one pass, as one after the other: np.add.at adds in
        index order, and the additions are ordered by deposit, then its lower before its upper
        range sample, so the grid is the same to the bit."""
        if not pending:
            return
        call = np.concatenate([np.full(len(x[1]), j) for j, x in enumerate(pending)])
        beam, rho, amp = (np.concatenate(x) for x in zip(*pending))
        pending.clear()
        s = (rho - self.m.radius) / self.dr
        ok = np.isfinite(s) & (s >= 0) & (s < self.ns - 1) & (amp != 0)
        call, b, s, a = call[ok], beam[ok], s[ok], amp[ok]
        i0 = np.floor(s).astype(int)
        f = s - i0
        order = np.argsort(np.concatenate([2 * call, 2 * call + 1]), kind="stable")
        np.add.at(grid, (np.concatenate([b, b])[order], np.concatenate([i0, i0 + 1])[order]),
                  np.concatenate([a * (1 - f), a * f])[order])

    def _deposit2(self, grid, beam_f, rho_disp, amp):
        """Deposit at a fractional beam position (linear interpolation over two beams)."""
        beam_f = np.asarray(beam_f, float)
        ok = (beam_f >= 0) & (beam_f <= self.nb - 1)
        b0 = np.clip(np.floor(beam_f).astype(int), 0, self.nb - 2)
        g = beam_f - b0
        self._deposit(grid, b0[ok], np.asarray(rho_disp)[ok], (np.asarray(amp) * (1 - g))[ok])
        self._deposit(grid, b0[ok] + 1, np.asarray(rho_disp)[ok], (np.asarray(amp) * g)[ok])

    # ------------------------------------------------------------------ frame
    def simulate(self, scene: Scene, tank_from_probe: np.ndarray, rng: np.random.Generator,
                 event: str | None = None, event_param: float = 0.0, homogeneous: bool = False,
                 line_poses: np.ndarray | None = None) -> FrameResult:
        """Form one frame.

        Parameters
        ----------
        scene : Scene
        tank_from_probe : ndarray (4, 4)
            The probe's pose (all scan lines at once, unless ``line_poses`` is given).
        rng : numpy.random.Generator
        event : str, optional
            ``"bubble_ringdown"`` adds a bubble on the probe face at ``event_param`` (fraction
            of the half fan); other events are produced by the pose itself.
        homogeneous : bool
            Ignore surfaces and wires (speckle-statistics checks).
        line_poses : ndarray (n_beams, 4, 4), optional
            ``tank_from_probe`` at the instant each scan line (beam ``k``, left to right) is
            fired, for a probe moving while the scan lines are fired in sequence
            (:mod:`planecal.simulate.streams`): the surfaces, their echoes, reverberations and
            shadows are found per scan line. Wires and bubbles use ``tank_from_probe``.
        """
        md = self.cfg["media"]
        c = scene.speed
        nb, ns = self.nb, self.ns
        probe_from_tank = invert_rigid(tank_from_probe)
        r_face = self.rho_d - self.m.radius  # display range from the face (mm)
        r_true = r_face * (c / self.m.c0)
        structures: list[str] = []

        # ---- diffuse media
        water = scene.medium == "water"
        base_sc = md["water_scatter"] if water else md["gel_scatter"]
        sc_map = np.full((nb, ns), base_sc, np.float32)
        att_db_cm = md["water_attenuation_db_cm_mhz"] if water else md["gel_attenuation_db_cm_mhz"]
        att_path = np.broadcast_to(att_db_cm * self.f0 * 2 * r_true / 10.0, (nb, ns)).copy()  # dB
        grid = np.zeros((nb, ns), np.complex64)

        if homogeneous:
            first, first_kind, first_surface, hits = np.full(nb, np.inf), [""] * nb, [None] * nb, []
        else:
            first, first_kind, first_surface, hits = self._surface_hits(scene, tank_from_probe, line_poses)
        shadow = np.ones(nb, np.float32)
        if event == "bubble_ringdown":
            structures.append("bubble_ringdown")
            shadow = self._bubble_ringdown(grid, event_param, r_face, rng)
        if self._surface_echoes(grid, sc_map, scene, hits, first, first_surface, shadow, rng):
            structures.append("reverberation")
        if any(kd == "glass_floor" for kd in first_kind) and scene.name == "single_plane":
            structures.append("glass_floor")
        if any(kd == "tank_wall" for kd in first_kind):
            structures.append("tank_wall")
        if scene.wires is not None and not homogeneous:
            self._wire_echoes(grid, scene, probe_from_tank)
        if water and not homogeneous:
            self._free_bubbles(grid, first, rng)

        # ---- speckle field
        speck = (rng.standard_normal((nb, ns), dtype=np.float32) + 1j * rng.standard_normal((nb, ns), dtype=np.float32)) / np.sqrt(2)
        grid += (sc_map * shadow[:, None]).astype(np.float32) * speck

        field_ = self._psf(grid, r_face)
        env = self._receive(field_, att_path, r_face, water, rng)
        bmode = self._display(env)
        if any(s is not None and scene.surfaces[s].second is not None for s in first_surface):
            structures.append("second_surface")
        if water:
            structures.append("bubbles")
        return FrameResult(bmode, env, first, first_kind, structures)

    # ------------------------------------------------------------------ frame sections
    def _surface_hits(self, scene: Scene, tank_from_probe, line_poses=None):
        """Where each scan line, integrated over the elevation beam, meets each surface, and
        the first surface per line.

        ``line_poses`` (nb, 4, 4), optional: each scan line's own ``tank_from_probe``.

        Returns
        -------
        first : ndarray (nb,)
            Display range (mm from the apex) of the first surface hit per line (inf if none).
        first_kind : list of str
        first_surface : list of int or None
            Index into ``scene.surfaces`` of the first surface per line.
        hits : list of (rho_disp, theta, valid), each (nb, ne)
            Per surface: displayed range, incidence angle and validity per line and elevation offset.
        """
        m, nb = self.m, self.nb
        c, c0, R = scene.speed, m.c0, m.radius
        b_dir = np.stack([np.sin(self.phi), np.cos(self.phi), np.zeros(nb)], 1)  # (nb, 3) probe frame
        first = np.full(nb, np.inf)
        first_kind = [""] * nb
        first_surface = [None] * nb
        hits = []
        poses = np.broadcast_to(tank_from_probe, (nb, 4, 4)) if line_poses is None else np.asarray(line_poses, float)
        if poses.shape != (nb, 4, 4):
            raise ValueError(f"line_poses must be ({nb}, 4, 4), one pose per scan line, got {poses.shape}")
        Rk, tk = poses[:, :3, :3], poses[:, :3, 3]
        for si, surf in enumerate(scene.surfaces):
            # the plane in each scan line's probe frame: n_p = R^T n, d_p = n . t + d
            n = np.einsum("kji,j->ki", Rk, surf.plane[:3])
            d = tk @ surf.plane[:3] + surf.plane[3]
            nb_dot = np.einsum("ki,ki->k", b_dir, n)  # (nb,)
            nz = n[:, 2:3]
            with np.errstate(divide="ignore", invalid="ignore"):
                r = -(d + R * nb_dot) / nb_dot  # central ray: range from face
            r = np.where(np.isfinite(r), r, -1.0)[:, None] + 0 * self.e_std[None]
            for _ in range(4):  # Newton on n.P(r) + d = 0, P(r) = (R + r) b + e sigma(r) z
                sig, dsig = self.elevation_sigma(r), self.elevation_sigma_slope(r)
                f = (R + r) * nb_dot[:, None] + self.e_std[None] * sig * nz + d[:, None]
                df = nb_dot[:, None] + self.e_std[None] * dsig * nz
                with np.errstate(divide="ignore", invalid="ignore"):
                    r = r - np.where(np.abs(df) > 1e-9, f / df, np.nan)
            sig, dsig = self.elevation_sigma(r), self.elevation_sigma_slope(r)
            P = (R + r)[..., None] * b_dir[:, None, :] + (self.e_std[None] * sig)[..., None] * np.array([0, 0, 1.0])
            Pt = np.einsum("kij,kej->kei", Rk, P) + tk[:, None, :]
            tang = b_dir[:, None, :] + (self.e_std[None] * dsig)[..., None] * np.array([0, 0, 1.0])
            cos_t = np.abs(np.einsum("kej,kj->ke", tang, n)) / np.linalg.norm(tang, axis=-1)
            theta = np.arccos(np.clip(cos_t, 0, 1))
            valid = np.isfinite(r) & (r > 0.5) & (r < m.depth * c / c0 + 5)
            if surf.kind == "tank_wall":
                hx, hy, wl = scene.walls_box
                valid &= (Pt[..., 2] < wl) & (Pt[..., 2] > 0)
            else:
                valid &= np.abs(Pt[..., 2] - scene.height(Pt[..., 0], Pt[..., 1])) < 1e-6
            rho_disp = R + r * (c0 / c)
            hits.append((rho_disp, theta, valid))
        # first surface per line = smallest central-ish range among valid hits
        for si, (rho_disp, theta, valid) in enumerate(hits):
            rc = np.where(valid, rho_disp, np.inf).min(axis=1)
            better = rc < first
            first = np.where(better, rc, first)
            for k in np.nonzero(better)[0]:
                first_surface[k] = si
        for k in range(nb):
            if first_surface[k] is not None:
                s = scene.surfaces[first_surface[k]]
                first_kind[k] = f"plane:{s.index}" if s.kind == "plane" else s.kind
        return first, first_kind, first_surface, hits

    def _bubble_ringdown(self, grid, event_param, r_face, rng):
        """A bubble on the probe face at ``event_param`` (fraction of the half fan): adds its
        ring-down streak to ``grid``; returns the shadow it casts per line, (nb,)."""
        m, nb, ns, cfg = self.m, self.nb, self.ns, self.cfg
        centre = (event_param * m.half_angle + m.half_angle) / (self.phi[1] - self.phi[0])
        half_w = 0.5 * cfg["distractors"]["ringdown_bubble_mm"] / m.radius / (self.phi[1] - self.phi[0])
        kk = np.arange(nb)
        prof = np.clip(1.0 - np.abs(kk - centre) / max(half_w, 1.0), 0, 1).astype(np.float32)
        shadow = 1.0 - 0.85 * prof
        amp = cfg["distractors"]["ringdown_amplitude"] * np.exp(-r_face / cfg["distractors"]["ringdown_decay_mm"])
        # the ring-down: the bubble rings at the probe's frequency, a long coherent echo train;
        # in baseband its phase drifts slowly (random walk), its amplitude decays
        drift = np.cumsum(rng.normal(0.0, 0.05, ns))
        ring = amp * (1.0 + 0.25 * rng.standard_normal(ns)) * np.exp(1j * drift)
        grid += (prof[:, None] * ring[None, :]).astype(np.complex64)
        return shadow

    def _surface_echoes(self, grid, sc_map, scene: Scene, hits, first, first_surface, shadow, rng) -> bool:
        """Deposit the first surface's echo on each line (later surfaces are shadowed), its
        reverberations and back face, and attenuate the scatterers below it (``sc_map``, in
        place). Returns whether a visible reverberation was formed.

        The lines are computed together, by first surface; the random draws and the deposits keep
        the order of a loop over the lines (each line's draws, then its echo, its two
        reverberations, its back face), so the frame is the same to the bit."""
        m, c, c0, R = self.m, scene.speed, self.m.c0, self.m.radius
        surf_speed = lambda surf, c_med: surf.second[1] if surf.second is not None else c_med
        rf = self.cfg["surfaces"]["probe_face_reflectance"]
        beams = np.array([k for k in range(self.nb) if first_surface[k] is not None], dtype=int)
        if not len(beams):
            return False
        ne = len(self.e_w)
        # line after line, the real then the imaginary part of its diffuse echo: one call of the
        # generator gives the same numbers as those calls in turn
        z = rng.standard_normal(len(beams) * 2 * ne).reshape(len(beams), 2, ne)
        row_of = np.full(self.nb, -1)
        row_of[beams] = np.arange(len(beams))
        deposits: dict[int, list] = {}  # line -> its deposits, in the order of the loop
        any_rev = False
        for si in sorted({first_surface[k] for k in beams}):
            surf = scene.surfaces[si]
            ks = np.array([k for k in beams if first_surface[k] == si], dtype=int)
            rho_disp, theta, valid = hits[si][0][ks], hits[si][1][ks], hits[si][2][ks]  # (lines, ne)
            sh = shadow[ks][:, None]
            w = self.e_w * valid
            spec = surf.specular * np.exp(-0.5 * (theta / surf.lobe) ** 2)
            zk = z[row_of[ks]]
            diff = surf.diffuse * np.cos(theta) * (zk[:, 0] + 1j * zk[:, 1]) / np.sqrt(2)
            a = (w * (spec + diff)) * sh
            for j, k in enumerate(ks):
                deposits[int(k)] = [(np.full(ne, k), rho_disp[j], a[j])]
            # reverberations probe face <-> surface at 2x and 3x the face-to-surface range
            for order in (2, 3):
                ar = w * rf ** (order - 1) * (spec / max(surf.specular, 1e-9)) ** order * surf.specular * sh
                rr = R + order * (rho_disp - R)
                strong = np.any(ar > 0.02 * surf.specular * w.max(axis=1)[:, None], axis=1)
                near = np.where(np.isnan(rr), np.inf, rr).min(axis=1) < R + m.depth  # nanmin, silent on all-NaN
                any_rev = any_rev or bool(np.any(strong & near))
                ar = ar.astype(np.complex64)
                for j, k in enumerate(ks):
                    deposits[int(k)].append((np.full(ne, k), rr[j], ar[j]))
            # the plate's back face, seen through the plate
            if surf.second is not None:
                thick, c_pl, a2 = surf.second
                path = thick / np.maximum(np.cos(theta), 0.2)
                extra = c0 * (path / c_pl)  # displayed extra range (mm)
                loss = 10 ** (-(surf.behind_attenuation * self.f0 * 2 * path / 10.0) / 20.0)
                back = (w * a2 * spec * loss * sh).astype(np.complex64)
                for j, k in enumerate(ks):
                    deposits[int(k)].append((np.full(ne, k), rho_disp[j] + extra[j], back[j]))
            # below the surface: shadowed, attenuating material (applied to its own scatterers only:
            # reverberations never travel through it)
            fk = first[ks][:, None]
            below = self.rho_d[None, :] > fk
            extra_db = surf.behind_attenuation * self.f0 * 2 * (self.rho_d[None, :] - fk) * (c0 / surf_speed(surf, c)) / 10.0
            with np.errstate(over="ignore"):  # above the surface the values are computed, not used
                sc_map[ks] = np.where(below, surf.behind_scatter * 10 ** (-extra_db / 20.0), sc_map[ks])
        pending = [item for k in beams for item in deposits[int(k)]]
        self._flush(grid, pending)
        return any_rev

    def _wire_echoes(self, grid, scene: Scene, probe_from_tank):
        """Point scatterers where each wire crosses the elevation beam."""
        m, R = self.m, self.m.radius
        for (pnt, dvec) in scene.wires:
            p = probe_from_tank[:3, :3] @ pnt + probe_from_tank[:3, 3]
            dv = probe_from_tank[:3, :3] @ dvec
            if abs(dv[2]) < 1e-6:
                continue
            # sample the wire around its crossing of the scan plane
            s0 = -p[2] / dv[2]
            ss = s0 + np.linspace(-4, 4, 33) / abs(dv[2])
            X = p[None] + ss[:, None] * dv[None]
            rho = np.hypot(X[:, 0], X[:, 1])
            ph = np.arctan2(X[:, 0], X[:, 1])
            sig = self.elevation_sigma(rho - R)
            we = np.exp(-0.5 * (X[:, 2] / sig) ** 2) * (ss[1] - ss[0]) * abs(dv[2]) / (np.sqrt(2 * np.pi) * sig)
            bf = (ph + m.half_angle) / (self.phi[1] - self.phi[0])
            self._deposit2(grid, bf, m.display_range(rho, scene.speed), (self.cfg["surfaces"]["wire"] * we).astype(np.complex64))

    def _free_bubbles(self, grid, first, rng):
        """Free bubbles in the water, in front of the first surface."""
        m, nb = self.m, self.nb
        nbub = rng.poisson(self.cfg["media"]["bubbles_per_frame"])
        for _ in range(nbub):
            bf = rng.uniform(0, nb - 1)
            rd = m.radius + rng.uniform(2, 0.9 * m.depth)
            kb = int(round(bf))
            if rd < first[kb]:
                e = rng.normal() * 1.0
                self._deposit2(grid, np.array([bf]), np.array([rd]),
                               np.array([rng.uniform(3, 12) * np.exp(-0.5 * e * e)], np.complex64))

    def _psf(self, grid, r_face):
        """Lateral PSF (angular, constant in beams) then axial (two kernels blended by depth)."""
        re, im = np.ascontiguousarray(grid.real), np.ascontiguousarray(grid.imag)
        one = np.ones(1, np.float32)
        out = []
        for ch in (re, im):
            lat = cv2.sepFilter2D(ch, cv2.CV_32F, one, self.k_lat, borderType=cv2.BORDER_REFLECT)  # along beams (rows)
            a0 = cv2.sepFilter2D(lat, cv2.CV_32F, self.k_ax[0], one, borderType=cv2.BORDER_REFLECT)
            a1 = cv2.sepFilter2D(lat, cv2.CV_32F, self.k_ax[1], one, borderType=cv2.BORDER_REFLECT)
            t = (r_face / self.m.depth).astype(np.float32)[None, :]
            out.append(a0 * (1 - t) + a1 * t)
        return out[0] + 1j * out[1]

    def _receive(self, field_, att_path, r_face, water, rng):
        """Attenuation and TGC, receiver noise entering before the TGC: the envelope (nb, ns)."""
        md = self.cfg["media"]
        tgc_db_cm = md["tgc_water_db_cm"] if water else md["tgc_gel_db_cm"]
        tgc = 10 ** ((tgc_db_cm * r_face / 10.0) / 20.0)
        att = 10 ** (-att_path / 20.0)
        noise = (rng.standard_normal((self.nb, self.ns), dtype=np.float32)
                 + 1j * rng.standard_normal((self.nb, self.ns), dtype=np.float32)) / np.sqrt(2)
        return np.abs((field_ * att + md["electronic_noise"] * noise) * tgc[None, :]).astype(np.float32)

    def _display(self, env):
        """Log compression and scan conversion: the (H, W) uint8 B-mode, zero outside the fan."""
        sc = self.cfg["scanner"]
        ref = 30.0  # amplitude displayed white at 0 dB gain (a strong specular echo)
        dbv = 20 * np.log10(np.maximum(env, 1e-6) / ref) + sc["gain_db"]
        gray = np.clip((dbv + sc["dynamic_range_db"]) / sc["dynamic_range_db"], 0, 1) * 255.0
        img = cv2.remap(gray.astype(np.float32), self.map_s, self.map_b, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        img = np.where(self.mask, img, 0)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)
