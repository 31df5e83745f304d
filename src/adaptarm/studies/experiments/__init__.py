"""The paper reproductions, one module per paper. Each ``run(out_dir)`` returns a section."""

from dataclasses import dataclass, field

__all__ = ["Section"]


@dataclass
class Section:
    """One report section: its markdown (figures are linked inside it) and the numbers behind it."""

    title: str
    markdown: str
    numbers: dict = field(default_factory=dict)
