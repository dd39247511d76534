"""Logging of the workflow's rule scripts: one format, into the rule's ``log:`` file."""

import logging
import os
import sys

__all__ = ["log_to"]


def log_to(path: str, job: str, stderr: bool = False) -> None:
    """Append this process's log records (INFO and up) to ``path``.

    An exception that ends the script is logged there too, with its traceback, as ``"<job>
    failed"`` (e.g. ``job = "SfM of results/videos/v1/undistorted"``), then reported as usual.
    ``stderr=True`` also sends the process's standard error (file descriptor 2, where native
    libraries such as COLMAP's glog write) to ``path``.
    """
    stream = open(path, "a")  # open for the life of the process
    if stderr:
        os.dup2(stream.fileno(), 2)
    logging.basicConfig(
        stream=stream, level=logging.INFO, format="%(asctime)s %(name)s %(message)s"
    )
    report = sys.excepthook

    def log_and_report(kind, error, traceback):
        logging.getLogger().error("%s failed", job, exc_info=(kind, error, traceback))
        report(kind, error, traceback)

    sys.excepthook = log_and_report
