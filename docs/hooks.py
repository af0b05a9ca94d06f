"""MkDocs hooks: tables rendered from the code, so the docs cannot drift from it."""

from __future__ import annotations

import dataclasses

from quadsim_jax.agents.configs import ALGORITHMS, RunConfig, help_text
from quadsim_jax.config import ranges_markdown

SECTIONS = ("trainer", "network", "env", "run")


def run_config_defaults() -> str:
    """Per section of `RunConfig`, each field's flag, its default per algorithm and its help text."""
    defaults = {algo: RunConfig.default(algo) for algo in ALGORITHMS}
    out = []
    for section in SECTIONS:
        fields = {}
        for algo, config in defaults.items():
            for field in dataclasses.fields(getattr(config, section)):
                fields.setdefault(field.name, (help_text(field), {}))[1][algo] = getattr(
                    getattr(config, section), field.name
                )
        out += [
            f"**`{section}`**",
            "",
            "| flag | " + " | ".join(ALGORITHMS) + " | meaning |",
            "|---|" + "---|" * (len(ALGORITHMS) + 1),
        ]
        for name, (text, values) in fields.items():
            cells = " | ".join(f"`{values[a]}`" if a in values else "" for a in ALGORITHMS)
            out.append(f"| `--{name.replace('_', '-')}` | {cells} | {text} |")
        out.append("")
    return "\n".join(out)


def on_page_markdown(markdown: str, **kwargs) -> str:
    """Fills the markers of the generated tables."""
    markdown = markdown.replace("<!-- field-ranges -->", ranges_markdown())
    return markdown.replace("<!-- run-config-defaults -->", run_config_defaults())
