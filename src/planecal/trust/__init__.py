"""Trust: is a calibration determined by its measurements, and does the model explain them?

One module per concern:

- :mod:`~planecal.trust.metric`: millimetres of mapped points, the unit of every judgement;
- :mod:`~planecal.trust.directions`: the calibration's independent directions, in words;
- :mod:`~planecal.trust.conditions`: the paper's section 4.3 degenerate configurations and
  the motion advice;
- :mod:`~planecal.trust.observability`: which directions are determined; the refusal;
- :mod:`~planecal.trust.fit`: the goodness-of-fit test;
- :mod:`~planecal.trust.uncertainty`: the delete-one-frame jackknife;
- :mod:`~planecal.trust.assess`: all of the above on one refined calibration;
- :mod:`~planecal.trust.competing`: whether a competing surface is information or a warning;
- :mod:`~planecal.trust.declared`: the numbers typed into dataset.yaml behind the planes;
- :mod:`~planecal.trust.sensitivity`: how far each of them moves the calibration;
- :mod:`~planecal.trust.consistency`: what the data say about the declared planes;
- :mod:`~planecal.trust.axial`: the axial scale against the declared speeds and spacing;
- :mod:`~planecal.trust.basis`: what the accuracy rests on, and whether each number is verified;
- :mod:`~planecal.trust.declared_checks`: all of these, with their warnings;
- :mod:`~planecal.trust.validation`, :mod:`~planecal.trust.validated`: the wire phantom's PRA
  against the prediction, and in the verdict;
- :mod:`~planecal.trust.verdict`: plausibility checks, ``confident`` and ``consistent``;
- :mod:`~planecal.trust.report`: the Markdown report section;
- :mod:`~planecal.trust.options`: :class:`DiagnosticsOptions` (config section ``diagnostics``).
"""

from planecal import lazy_exports

_EXPORTS = {
    "DiagnosticsOptions": "planecal.trust.options",
    "assess": "planecal.trust.assess",
    "diagnostics_markdown": "planecal.trust.report",
    "jackknife": "planecal.trust.uncertainty",
    "verdict": "planecal.trust.verdict",
}


# re-exports are imported on first use (planecal.lazy_exports)
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = sorted(_EXPORTS)
