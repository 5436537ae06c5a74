"""Long commands' report lines: logging in the library, plain stdout lines through the CLI, child processes included."""

import logging

from fusionnav.parallel import run_side_by_side
from fusionnav.reporting import report_on_stdout


def report_a_line(task: int) -> int:
    logging.getLogger("fusionnav.train").info("grid search %d", task)
    return task


def test_report_lines_are_printed_plain_on_stdout_once_asked(capfd):
    report_on_stdout()
    report_on_stdout()  # a second call adds no second handler
    logging.getLogger("fusionnav.reproduce").info("stage 1/11: record")
    assert capfd.readouterr().out == "stage 1/11: record\n"


def test_processes_side_by_side_print_their_report_lines_too(capfd):
    report_on_stdout()
    assert sorted(result for _, result in run_side_by_side(report_a_line, [1, 2], 2)) == [1, 2]
    out = capfd.readouterr().out
    assert "grid search 1\n" in out and "grid search 2\n" in out
