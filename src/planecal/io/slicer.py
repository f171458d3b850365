"""The calibration as an ITK transform file that 3D Slicer loads as the ImageToProbe transform.

3D Slicer (and SlicerIGT) work in RAS; with PLUS data a frame's coordinates are used as RAS
coordinates unchanged (OpenIGTLink is RAS; Slicer's sequence-metafile importer places frame
pixel ``(i, j)`` at ``(i * ElementSpacing, j * ElementSpacing, 0)`` of the image frame, spacing
1 in PLUS files), so ``M = marker_from_image`` is the ``ImageToProbe`` matrix in Slicer's RAS
as it is. Slicer reads and writes transform files through ITK (``vtkITKTransformConverter``,
``vtkMRMLTransformStorageNode``), which differs in two ways:

- ITK is LPS: ``T_lps = F T_ras F`` with ``F = diag(-1, -1, 1, 1)`` (its own inverse);
- ITK stores the resampling transform, which Slicer takes as the node's *transform from
  parent*: for the ImageToProbe node (child Image, parent Probe) that is ProbeToImage.

So the file holds ``inv(F M F)`` (= ``F inv(M) F``) as an ``AffineTransform_double_3_3``
(parameters: the 3 x 3 matrix row by row, then the translation; ``FixedParameters`` = the
centre, 0 0 0). Loaded in Slicer, the node's ``GetMatrixTransformToParent`` is ``M`` again;
read with SimpleITK, ``TransformPoint`` maps a Probe-frame point in LPS to the image frame in
LPS (the inverse direction).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planecal.errors import DatasetError
from planecal.io.atomic import write_text

RAS_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])
ITK_HEADER = "#Insight Transform File V1.0"


def slicer_path(json_path) -> Path:
    """Where the Slicer transform goes beside ``json_path``: ``x.json`` -> ``x_ImageToProbe.tfm``."""
    p = Path(json_path)
    return p.with_name(p.stem + "_ImageToProbe.tfm")


def itk_from_parent_lps(matrix) -> np.ndarray:
    """``inv(F M F)``: the matrix an ITK file holds for Slicer's to-parent RAS matrix ``M``."""
    M = np.asarray(matrix, dtype=float).reshape(4, 4)
    return np.linalg.inv(RAS_LPS @ M @ RAS_LPS)


def slicer_to_parent_ras(itk_matrix) -> np.ndarray:
    """The inverse of :func:`itk_from_parent_lps`: Slicer's to-parent RAS matrix of a file's."""
    A = np.asarray(itk_matrix, dtype=float).reshape(4, 4)
    return RAS_LPS @ np.linalg.inv(A) @ RAS_LPS


def itk_transform_text(matrix) -> str:
    """The ITK text transform file (``.tfm``) of the ImageToProbe matrix ``matrix`` (4, 4)."""
    A = itk_from_parent_lps(matrix)
    params = list(A[:3, :3].ravel()) + list(A[:3, 3])
    return (f"{ITK_HEADER}\n#Transform 0\nTransform: AffineTransform_double_3_3\n"
            f"Parameters: {' '.join(repr(float(x)) for x in params)}\nFixedParameters: 0 0 0\n")


def write_slicer_transform(path, matrix) -> Path:
    """Write ``matrix`` (``marker_from_image``, PLUS's ImageToProbe) as a Slicer-loadable ITK
    transform file, atomically. Returns the path."""
    M = np.asarray(matrix, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)) or abs(np.linalg.det(M[:3, :3])) < 1e-300:
        raise ValueError(f"{path}: expected a finite, invertible 4x4 matrix")
    write_text(path, itk_transform_text(M))
    return Path(path)


def read_slicer_transform(path) -> np.ndarray:
    """Read an ``AffineTransform`` ``.tfm`` back as Slicer's to-parent RAS matrix (4, 4)."""
    p = Path(path)
    fields = {}
    for line in p.read_text().splitlines():
        if ":" in line and not line.startswith("#"):
            k, v = line.split(":", 1)
            fields[k.strip()] = v.split()
    kind = (fields.get("Transform") or ["?"])[0]
    if not kind.startswith(("AffineTransform_", "MatrixOffsetTransformBase_")) or not kind.endswith("_3_3"):
        raise DatasetError(f"{p}: transform {kind!r}: expected a 3-D AffineTransform")
    prm = np.array(fields["Parameters"], dtype=float)
    centre = np.array(fields.get("FixedParameters", ["0", "0", "0"]), dtype=float)
    A = np.eye(4)
    A[:3, :3] = prm[:9].reshape(3, 3)
    A[:3, 3] = prm[9:12] + centre - A[:3, :3] @ centre  # ITK: offset = translation + centre - A centre
    return slicer_to_parent_ras(A)
