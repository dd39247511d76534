"""Workarounds for Snakemake bugs the workflow meets, each applied only while the bug is there.

Each workaround probes the behaviour it corrects and changes nothing when Snakemake behaves
otherwise (fixed, or changed in a way the workaround does not know). Its test
(``tests/test_snakemake_workarounds.py``) fails once the installed Snakemake no longer shows the
bug, so that the workaround is removed then.
"""

from __future__ import annotations

__all__ = ["empty_params_change_lists_files", "list_only_changed_params"]


def empty_params_change_lists_files() -> bool:
    """Whether ``snakemake.persistence.ParamsChange`` shows the bug of Snakemake 9.27 that
    ``--list-changes params`` lists every output.

    ``Persistence.params_changed`` folds one ``ParamsChange`` per output file with ``|``; ``|``
    returns its right operand when the left one is empty, so an empty (false) change carries
    the files of the outputs whose params did not change, and ``--list-changes`` iterates it.
    The probe: an empty change or-ed with an empty change of file ``a`` is false and iterates
    ``a``. False when the class is gone or behaves otherwise.
    """
    try:
        from snakemake.persistence import ParamsChange

        change = ParamsChange() | ParamsChange(files={"a"})
        return not change and list(change) == ["a"]
    except Exception:  # any other shape of the internal: not the bug this corrects
        return False


def list_only_changed_params() -> bool:
    """Make ``--list-changes params`` list only the outputs whose params changed, if
    :func:`empty_params_change_lists_files`: an empty ``ParamsChange`` then iterates no file (a
    real change still iterates its files). Idempotent; returns whether it patched the class.
    """
    if not empty_params_change_lists_files():
        return False
    from snakemake.persistence import ParamsChange

    iterate = ParamsChange.__iter__

    def changed_files(change):
        return iterate(change) if change else iter(())

    ParamsChange.__iter__ = changed_files
    return True
