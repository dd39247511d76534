"""Logging of the workflow's rule scripts: one format, into the rule's ``log:`` file."""

import logging

__all__ = ["log_to"]


def log_to(path: str) -> None:
    """Append this process's log records (INFO and up) to ``path``."""
    logging.basicConfig(
        filename=path,
        level=logging.INFO,
        format="%(asctime)s %(name)s %(message)s",
    )
