"""Options of the trial study and its tables (config sections ``trials`` and ``report``)."""

from __future__ import annotations

from planecal.options import Options, section


@section("trials")
class TrialsOptions(Options):
    """The study's random trials (descriptions in the schema).

    Attributes
    ----------
    n_frames : tuple of int
        The numbers of frames N drawn per trial.
    count : int
        Trials per N.
    seed : int
        Seed of the frame draws (:func:`planecal.study.trials.trial_seed`).
    """

    n_frames: tuple
    count: int
    seed: int


@section("report")
class ReportOptions(Options):
    """Tables and figures (descriptions in the schema).

    Attributes
    ----------
    table_rows : tuple of int
        The values of N shown as rows of Table 1.
    """

    table_rows: tuple
