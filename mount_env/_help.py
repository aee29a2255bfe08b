"""One help format for every command line of the project (``python -m mount_env``, the scripts).

argparse's own formatters each do half of it: ``ArgumentDefaultsHelpFormatter`` appends every
default, ``RawDescriptionHelpFormatter`` keeps a description's line breaks (the usage lists the
scripts' docstrings give). :class:`HelpFormatter` does both, and appends "(default: ...)" only
where the help does not already state its default in words (many flags default to ``None`` and
say what that means, such as "each problem's own budget"), and not to on/off switches.
"""

import argparse

__all__ = ["HelpFormatter"]


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Line breaks of the description kept; "(default: X)" after any help that does not say it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if "default" in text.lower() or action.nargs == 0 or action.default is argparse.SUPPRESS:
            return text
        if not action.option_strings and action.nargs not in (argparse.OPTIONAL, "*"):
            return text  # a required positional has no default
        return f"{text} (default: %(default)s)"
