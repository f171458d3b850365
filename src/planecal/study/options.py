"""Options of the trial study, its tables and its error budget (config sections ``trials``,
``report`` and ``error_budget``)."""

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


@section("error_budget")
class ErrorBudgetOptions(Options):
    """The error budget (config section ``error_budget``; descriptions in the schema).

    Attributes
    ----------
    full : bool
    n_frames : tuple of int
    count, full_count : int
        Trials per N and source (``full_count`` with ``full``): see :attr:`trials`.
    click_px, click_growth : float
    outlier_fractions, line_noise_px : tuple of float
    all_outlier_fraction, all_line_noise_px : float
    paper_tracking : str
    """

    full: bool
    n_frames: tuple
    count: int
    full_count: int
    click_px: float
    click_growth: float
    outlier_fractions: tuple
    line_noise_px: tuple
    all_outlier_fraction: float
    all_line_noise_px: float
    paper_tracking: str

    @property
    def trials(self) -> int:
        """Trials per N and source."""
        return int(self.full_count if self.full else self.count)
