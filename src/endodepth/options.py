"""Stage options: one frozen dataclass per config section, built by ``from_config``.

Each stage's options class (``SfmOptions``, ``PointFilterOptions``, ...) derives from
:class:`StageOptions`, names its section in ``section`` and writes its defaults once, as field
defaults. ``from_config`` takes the section as ``workflow/schemas/config.schema.yaml`` defines it:
the same key names, lists become tuples, a nested section becomes its own options class, and an
unknown key is an error naming it. ``tests/test_options.py`` checks that every schema default
equals the field default.
"""

from __future__ import annotations

from dataclasses import fields
from typing import ClassVar, Self

__all__ = ["StageOptions"]


class StageOptions:
    """Base of the frozen option dataclasses; subclasses set ``section`` (a config path)."""

    section: ClassVar[str]

    @classmethod
    def from_config(cls, section: dict) -> Self:
        """Build from the config section ``section`` (keys missing there keep their default)."""
        defaults = {field.name: field.default for field in fields(cls)}
        unknown = sorted(set(section) - set(defaults))
        if unknown:
            raise ValueError(
                f"config section {cls.section}: unknown key(s) {unknown}; known: {sorted(defaults)}"
            )
        values = {}
        for key, value in section.items():
            if isinstance(defaults[key], StageOptions):
                value = type(defaults[key]).from_config(value)
            elif isinstance(value, list):
                value = tuple(value)
            values[key] = value
        return cls(**values)
