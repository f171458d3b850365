"""The numbers a user declares that a known-plane calibration depends on.

A known-plane calibration fits image lines to the phantom's planes expressed in each frame's
probe-marker frame. Those marker-frame planes are made of the tracked poses and of numbers
typed into ``dataset.yaml`` (docs/dataset_format.md):

- ``markers.<probe>.square_mm``: the probe board's square. With fixed intrinsics, a planar
  board's PnP pose scales exactly with the declared square: declaring it ``(1 + e)`` times
  larger scales every recovered ``station_from_marker`` translation ``p_m`` by ``(1 + e)``,
  rotation unchanged;
- ``markers.<phantom marker>.square_mm``: likewise the phantom's ``station_from_phantom``
  translation ``p_p`` (when the phantom is located by its ``pose_image``);
- ``phantoms.<phantom>.planes[i]``: each plane ``(n, d)`` in the phantom's marker frame.

With ``n_s = R_p n`` (the plane's normal in the station frame), the marker-frame plane of a
frame is ``n_m = R_m^T n_s``, ``d_m = d - n_s.p_p + n_s.p_m``. Its derivatives:

- probe square, per unit relative change: ``dd_m = n_s.p_m``, ``dn_m = 0``;
- phantom square, per unit relative change: ``dd_m = -n_s.p_p``, ``dn_m = 0``;
- plane offset ``d``: ``dd_m = 1``;
- plane tilt by a small angle about an in-plane axis through the pivot ``c`` (phantom frame),
  along the tangent direction ``e``: ``dn = e``, ``dd = -e.c``; in the marker frame
  ``dn_m = R_m^T R_p e``, ``dd_m = -e.c - (R_p e).p_p + (R_p e).p_m``.

The speeds of sound and the nominal spacing are declared numbers too, but a known-plane
calibration does not use them: its scales are estimated from the data (the speeds enter only
the validation's speed-of-sound correction, the nominal spacing only the scale plausibility
check and the scan geometry of the physics prior).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planecal.geometry import invert_rigid


@dataclass(frozen=True, eq=False)
class DeclaredGeometry:
    """The declared numbers and the tracked poses behind one sequence's marker-frame planes.

    Attributes
    ----------
    sequence, phantom : str
    planes : ndarray, shape (P, 4)
        The phantom's declared planes ``(n, d)``, unit normals, in its marker frame.
    station_from_phantom : ndarray, shape (4, 4)
    station_from_marker : dict of int -> ndarray (4, 4)
        The probe marker's pose per tracked frame id.
    probe_marker : str or None
        Key of the probe board in ``markers`` (camera tracking), else None.
    probe_square_mm : float or None
    phantom_marker : str or None
        Key of the phantom's board, when its pose comes from its ``pose_image``.
    phantom_square_mm : float or None
    probe_squares_across, phantom_squares_across : int or None
        Squares along each board's longer side (inner-corner columns + 1).
    speeds_m_s : dict
        ``scanner``, ``calibration_medium``, ``validation_medium`` (may be None).
    nominal_spacing_mm : tuple or None
    probe_square_tolerance_mm, phantom_square_tolerance_mm : float or None
        The boards' ``square_tolerance_mm``: declared as measured to +- this (None: nominal).
    plane_tolerances : tuple or None
        Per plane, ``(offset_mm, normal_deg)`` declared as measured (either may be None).
    camera : bool
        Camera tracking (the boards' common print scale matters: :mod:`planecal.trust.axial`).
    """

    sequence: str
    phantom: str
    planes: np.ndarray
    station_from_phantom: np.ndarray
    station_from_marker: dict
    probe_marker: str | None = None
    probe_square_mm: float | None = None
    phantom_marker: str | None = None
    phantom_square_mm: float | None = None
    probe_squares_across: int | None = None
    phantom_squares_across: int | None = None
    speeds_m_s: dict | None = None
    nominal_spacing_mm: tuple | None = None
    probe_square_tolerance_mm: float | None = None
    phantom_square_tolerance_mm: float | None = None
    plane_tolerances: tuple | None = None
    camera: bool = False

    def plane_key(self, i: int) -> str:
        """The dataset.yaml field of plane ``i``."""
        return f"phantoms.{self.phantom}.planes[{i}]"

    def phantom_from_points(self, frames, X_marker) -> np.ndarray:
        """Marker-frame points (k, 3) of frames ``frames`` (k,) in the phantom's frame, (k, 3)."""
        T = np.stack([self.station_from_marker[int(f)] for f in frames])
        Xs = np.einsum("kij,kj->ki", T[:, :3, :3], X_marker) + T[:, :3, 3]
        Tp = invert_rigid(self.station_from_phantom)
        return Xs @ Tp[:3, :3].T + Tp[:3, 3]

    def marker_planes(self, frames, plane_ids, planes=None, station_from_phantom=None, probe_scale: float = 1.0):
        """Marker-frame planes (K, 4) of measurements ``(frames[k], plane_ids[k])``.

        ``planes`` (P, 4) and ``station_from_phantom`` replace the declared ones, and
        ``probe_scale`` scales the probe's tracked translations (what another declared probe
        square would give); by default the declared geometry, which reproduces the tracking
        stage's planes.
        """
        planes = self.planes if planes is None else np.asarray(planes, float)
        Tp = self.station_from_phantom if station_from_phantom is None else np.asarray(station_from_phantom, float)
        out = np.empty((len(frames), 4))
        for k, (f, p) in enumerate(zip(frames, plane_ids)):
            T = self.station_from_marker[int(f)].copy()
            T[:3, 3] *= probe_scale
            n_s = Tp[:3, :3] @ planes[int(p), :3]
            d_s = planes[int(p), 3] - n_s @ Tp[:3, 3]
            out[k, :3] = T[:3, :3].T @ n_s
            out[k, 3] = d_s + n_s @ T[:3, 3]
        return out


def declared_geometry(ds, tracking, sequence: str) -> DeclaredGeometry | None:
    """The declared numbers of a dataset's known-plane ``sequence`` with its tracked poses.

    Parameters
    ----------
    ds : planecal.dataset.Dataset
    tracking : planecal.tracking.TrackingResult
    sequence : str

    Returns
    -------
    DeclaredGeometry, or None for a sequence whose plane is estimated (``pose: unknown``).
    """
    seq = ds.sequences[sequence]
    ph = ds.phantoms[seq.phantom]
    if ph.pose_unknown or ph.planes is None or sequence not in tracking.sequences:
        return None
    pose = tracking.phantoms[seq.phantom]
    camera = ds.tracking == "camera"
    probe_marker = "probe" if camera and "probe" in ds.markers else None
    from_image = camera and pose.source == "pose_image" and ph.marker is not None
    sos = ds.speed_of_sound
    planes = np.asarray(ph.planes, float).reshape(-1, 4)
    planes = planes / np.linalg.norm(planes[:, :3], axis=1, keepdims=True)
    return DeclaredGeometry(
        sequence=sequence,
        phantom=seq.phantom,
        planes=planes,
        station_from_phantom=np.asarray(pose.camera_from_phantom, float),
        station_from_marker={int(f.id): np.asarray(f.camera_from_marker, float) for f in tracking.sequences[sequence].frames},
        probe_marker=probe_marker,
        probe_square_mm=float(ds.markers[probe_marker].square_mm) if probe_marker else None,
        phantom_marker=ph.marker if from_image else None,
        phantom_square_mm=float(ds.markers[ph.marker].square_mm) if from_image else None,
        probe_squares_across=int(ds.markers[probe_marker].columns) + 1 if probe_marker else None,
        phantom_squares_across=int(ds.markers[ph.marker].columns) + 1 if from_image else None,
        speeds_m_s={"scanner": float(sos.scanner), "calibration_medium": float(sos.calibration_medium),
                    "validation_medium": None if sos.validation_medium is None else float(sos.validation_medium)},
        nominal_spacing_mm=tuple(float(x) for x in ds.ultrasound.nominal_spacing_mm),
        probe_square_tolerance_mm=ds.markers[probe_marker].square_tolerance_mm if probe_marker else None,
        phantom_square_tolerance_mm=ds.markers[ph.marker].square_tolerance_mm if from_image else None,
        plane_tolerances=ph.plane_tolerances,
        camera=camera,
    )


def tangent_basis(n) -> np.ndarray:
    """Two orthonormal directions (3, 2) perpendicular to the unit normal ``n``: the tilt axes'
    partners (a tilt along ``e`` turns the plane about the in-plane axis ``n x e``). Chosen
    from the phantom frame's axes, so that a floor plane ``(0, 0, 1)`` tilts along x and y."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    e1 = np.eye(3)[(int(np.argmax(np.abs(n))) + 1) % 3]
    e1 = e1 - (e1 @ n) * n
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(n, e1)])


@dataclass(frozen=True)
class PlaneDerivatives:
    """Derivatives of the measurements' marker-frame planes with respect to declared numbers.

    Attributes
    ----------
    names : list of str
        One per column: ``probe_scale``, ``phantom_scale``, ``plane<i>_tilt1``, ``plane<i>_tilt2``
        (rad), ``plane<i>_offset`` (mm).
    dn : ndarray, shape (K, 3, Q)
        ``d n_m / d q`` per measurement and number.
    dd : ndarray, shape (K, Q)
        ``d d_m / d q``.
    tilt_axes : dict
        Per plane index: its tangent basis (3, 2) in the phantom frame.
    pivots : dict
        Per plane index: the pivot (3,) of its tilts, phantom frame.
    """

    names: list
    dn: np.ndarray
    dd: np.ndarray
    tilt_axes: dict
    pivots: dict


def plane_derivatives(decl: DeclaredGeometry, frames, plane_ids, *, scales: bool = True, planes=None,
                      pivots: dict | None = None) -> PlaneDerivatives:
    """Derivatives (see the module docstring) of measurements ``(frames[k], plane_ids[k])``.

    Parameters
    ----------
    decl : DeclaredGeometry
    frames, plane_ids : (K,) int
    scales : bool
        Include the probe and phantom square sizes (when the dataset declares them).
    planes : sequence of int, optional
        The planes whose tilts and offset are columns (default: those measured).
    pivots : dict, optional
        Per plane, the tilt pivot (3,) in the phantom frame (default: the plane's point nearest
        the phantom marker's origin, ``-d n``: a tilt then changes the normal with ``d`` kept,
        as editing the normal in dataset.yaml does).
    """
    frames = np.asarray(frames, int)
    plane_ids = np.asarray(plane_ids, int)
    K = len(frames)
    Tp = decl.station_from_phantom
    Rp, pp = Tp[:3, :3], Tp[:3, 3]
    Rm = np.stack([decl.station_from_marker[int(f)][:3, :3] for f in frames])
    pm = np.stack([decl.station_from_marker[int(f)][:3, 3] for f in frames])
    n_s = decl.planes[plane_ids, :3] @ Rp.T  # (K, 3)
    names, dn, dd = [], [], []
    if scales and decl.probe_square_mm is not None:
        names.append("probe_scale")
        dn.append(np.zeros((K, 3)))
        dd.append(np.einsum("ki,ki->k", n_s, pm))
    if scales and decl.phantom_square_mm is not None:
        names.append("phantom_scale")
        dn.append(np.zeros((K, 3)))
        dd.append(-(n_s @ pp))
    chosen = sorted(set(plane_ids.tolist())) if planes is None else list(planes)
    axes, piv = {}, {}
    for i in chosen:
        n, d = decl.planes[i, :3], decl.planes[i, 3]
        E = tangent_basis(n)
        c = -d * n if pivots is None or i not in pivots else np.asarray(pivots[i], float)
        axes[i], piv[i] = E, c
        on = plane_ids == i
        for j in range(2):
            e_s = Rp @ E[:, j]
            names.append(f"plane{i}_tilt{j + 1}")
            dn.append(np.where(on[:, None], np.einsum("kji,j->ki", Rm, e_s), 0.0))
            dd.append(np.where(on, -E[:, j] @ c - e_s @ pp + pm @ e_s, 0.0))
        names.append(f"plane{i}_offset")
        dn.append(np.zeros((K, 3)))
        dd.append(on.astype(float))
    return PlaneDerivatives(names, np.stack(dn, axis=2) if dn else np.zeros((K, 3, 0)),
                            np.stack(dd, axis=1) if dd else np.zeros((K, 0)), axes, piv)
