"""The paper reproductions, one module per paper. Each ``run(out_dir)`` returns a section."""

from dataclasses import dataclass, field


@dataclass
class Section:
    """One report section: markdown text, figure paths and tables (relative to the report)."""

    title: str
    markdown: str
    figures: list[tuple[str, str]] = field(default_factory=list)  # (relative path, caption)
    numbers: dict = field(default_factory=dict)
