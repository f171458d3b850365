"""A drop-in dataset (``data/<name>/dataset.yaml``): its typed objects, loading and validation.

- :mod:`~planecal.dataset.model`: the frozen objects (:class:`Dataset`, :class:`Sequence`, ...);
- :mod:`~planecal.dataset.yaml_schema`: reading the YAML and validating it against the schema;
- :mod:`~planecal.dataset.loader`: :func:`load`, the rules the schema cannot express;
- :mod:`~planecal.dataset.frames`: the ultrasound images of a sequence, wherever stored.

Examples
--------
>>> from planecal.dataset import load
>>> ds = load("data/sim_default")                      # doctest: +SKIP
>>> ds.sequences["single_plane"].frames[0].ultrasound  # doctest: +SKIP
PosixPath('.../data/sim_default/us/single_plane/0000.png')
"""

from planecal.dataset.loader import DATASET_FILE, GROUND_TRUTH_FILE, load, load_ground_truth
from planecal.dataset.model import (
    Board,
    CameraSpec,
    Dataset,
    Frame,
    Phantom,
    PlusSource,
    Sequence,
    SpeedOfSound,
    UltrasoundSpec,
    Validation,
    Wire,
)
from planecal.dataset.yaml_schema import load_yaml, schema

__all__ = [
    "DATASET_FILE",
    "GROUND_TRUTH_FILE",
    "Board",
    "CameraSpec",
    "Dataset",
    "Frame",
    "Phantom",
    "PlusSource",
    "Sequence",
    "SpeedOfSound",
    "UltrasoundSpec",
    "Validation",
    "Wire",
    "load",
    "load_ground_truth",
    "load_yaml",
    "schema",
]
