"""The ``facadex`` command: a group whose subcommands live in their own modules.

Subcommands are imported only when used, so ``facadex --help`` stays fast and a heavy
dependency of one command never slows another. Errors the library raises on purpose
(:class:`~facadex.errors.FacadexError`) become one line on stderr and the exit status of
:mod:`facadex.cli.exits`; anything else is a bug: its traceback, then status 70. Ctrl-C is 130.
"""

from __future__ import annotations

import importlib
import sys
import traceback

import click

from facadex import __version__
from facadex.cli.exits import INTERNAL_ERROR, INTERRUPTED, exit_code_for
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
    "view": "facadex.cli.view:view",
    "energy": "facadex.cli.energy:energy",
    "export": "facadex.cli.export:export",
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
            sys.exit(exit_code_for(exc))
        except (click.ClickException, click.exceptions.Exit, click.Abort):
            raise  # usage errors and explicit exits: click reports them
        except KeyboardInterrupt:
            click.echo("\nfacadex: interrupted; what was finished is kept (reconstruct: run the same command "
                       "again to resume)", err=True)
            sys.exit(INTERRUPTED)
        except Exception as exc:  # noqa: BLE001 - anything else is a bug: say so, with its traceback
            traceback.print_exc()
            click.echo(f"facadex: internal error ({type(exc).__name__}): {exc}; this is a bug in facadex, "
                       "please report it with the traceback above", err=True)
            sys.exit(INTERNAL_ERROR)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="facadex")
def cli():
    """Turn street-level panoramas and LOD1/LOD2 city models into LOD3 models with
    metric windows and doors."""
