"""The suite's own isolation: what one test sets up in-process does not reach the next."""

import logging

import pytest

pytestmark = pytest.mark.xdist_group("isolation")  # the two tests in order, on one worker


def test_a_command_line_run_in_process_sets_up_the_planecal_logger():
    from planecal.pipeline.jobs import setup_logging

    setup_logging()  # what planecal.cli.main does: a handler on this test's stderr, no propagation
    assert not logging.getLogger("planecal").propagate


def test_the_next_test_gets_the_logger_as_it_was():
    logger = logging.getLogger("planecal")
    assert logger.propagate  # caplog sees planecal's records again
    for h in logger.handlers:  # none writes to the closed stderr of the test before
        stream = getattr(h, "stream", None)
        assert stream is None or not stream.closed, h
