"""The ``facadex`` command: a group whose subcommands live in their own modules.

Subcommands are imported only when used, so ``facadex --help`` stays fast and a heavy
dependency of one command never slows another.
"""

from __future__ import annotations

import importlib
import sys

import click

from facadex import __version__
from facadex.errors import FacadexError

# command name -> "module:attribute"
COMMANDS = {
    "demo": "facadex.cli.demo:demo",
    "reconstruct": "facadex.cli.reconstruct:reconstruct",
    "validate": "facadex.cli.validate:validate",
    "evaluate": "facadex.cli.evaluate:evaluate",
    "evaluate-detector": "facadex.cli.detector:evaluate_detector",
    "train-detector": "facadex.cli.detector:train_detector",
    "benchmark": "facadex.cli.benchmark:benchmark",
    "fetch": "facadex.cli.fetch:fetch",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        target = COMMANDS.get(name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        return getattr(importlib.import_module(module_name), attr)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except FacadexError as exc:
            click.echo(f"facadex: error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="facadex")
def cli():
    """Turn street-level panoramas and LOD1/LOD2 city models into LOD3 models with
    metric windows and doors."""
