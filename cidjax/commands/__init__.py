"""Sub-commands of the `cidjax` CLI, one module each (see `cidjax.cli`)."""


def split_names(text: str) -> list[str]:
    """A comma-separated command-line list (`--planners a,b`) as names, blanks dropped."""
    return [name.strip() for name in text.split(",") if name.strip()]
