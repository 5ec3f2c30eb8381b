"""The ``fieldsdk`` command line: a thin click layer over the Python API.

Each command lives in its own module and is added to :data:`cli` here.
"""

from __future__ import annotations

import sys
import warnings

import click

from fieldsdk import __version__
from fieldsdk.cli.common import LineTracker, os_error_message
from fieldsdk.core.errors import FieldsdkError


class _Group(click.Group):
    """Turns fieldsdk's own errors, and the system's (disk full, read-only directory), into one
    clear line and a non-zero exit code. The line starts a line of its own even after a
    progress bar wrote to a stderr that is not a terminal."""

    def invoke(self, ctx: click.Context):
        stderr = sys.stderr
        tracker = LineTracker(stderr)
        sys.stderr = tracker
        shown = warnings.showwarning
        warnings.showwarning = self._warning_line(tracker)       # commands may show them their own way
        try:
            return super().invoke(ctx)
        except FieldsdkError as exc:
            self._fail(ctx, tracker, str(exc))
        except OSError as exc:
            self._fail(ctx, tracker, os_error_message(exc))
        finally:
            sys.stderr = stderr
            warnings.showwarning = shown

    @staticmethod
    def _warning_line(tracker: "LineTracker"):
        """Warnings as ``Warning: text``, one line each (not Python's file, line and source)."""
        def show(message, category, filename, lineno, file=None, line=None) -> None:
            tracker.end_line()
            click.echo(f"Warning: {message}", err=True)
        return show

    @staticmethod
    def _fail(ctx: click.Context, tracker: "LineTracker", message: str) -> None:
        tracker.end_line()
        click.echo(f"Error: {message}", err=True)
        ctx.exit(1)


#: every command: name -> (module of fieldsdk.cli, function). A command's module (and what it imports:
#: numpy, pydantic, torch) loads only when that command runs or is asked for, so ``fieldsdk --help``
#: stays fast; the one-line help of each is kept here for the command list (a test checks it against
#: the command's own docstring).
COMMANDS: dict[str, tuple[str, str, str]] = {
    "adapt": ("adapt", "adapt",
              'Adapt a refiner to the clips at DATA without ground truth (video.json or FIFA directory).'),
    "bench-refiners": ("train", "bench_refiners",
              'Geometry-only vs learned refiners on DATA/SPLIT: root error, World MPJPE, reprojection error.'),
    "demo": ("run", "demo",
              'Run the main job on the built-in example clip (simulated), print what it measured, draw its '
              'pictures (top view, broadcast overlay) and print the commands to try next.'),
    "evaluate": ("evaluate", "evaluate",
              'Evaluate on DATA (FIFA-layout directory or video.json with ground truth): --pred files and/or '
              '--refiner rows.'),
    "export": ("export", "export",
              "Export RESULTS (result .npz or .json files of `fieldsdk run`) to another tool's format."),
    "install-weights": ("train", "install_weights",
              'Copy trained weights MODEL to DEST (e.g. fieldsdk/refiners/shipped/tcn.safetensors), checked '
              'and re-stored.'),
    "plot": ("plot", "plot",
              'Draw DATA (a result .npz of `fieldsdk run`, or a clip with ground truth) as a figure.'),
    "plugins": ("info", "plugins",
              'List every registered plugin: kind, name, version, source package.'),
    "refiners": ("train", "refiners",
              'Every learned refiner architecture: parameters, input features, shipped weights.'),
    "run": ("run", "run",
              'Run the pipeline on DATA: video.json (or .video.json.gz) files, FIFA-layout directories, or '
              'directories of them.'),
    "schema": ("info", "schema",
              "Print the JSON Schema of a document: 'video' (video.json) or 'pipeline' (its config)."),
    "soup": ("train", "soup",
              'Average the parameters of fine-tunes of one source into one refiner: a weight soup, written to --out.'),
    "study": ("study", "study",
              'Train or reuse every configuration of the paper on DATA_ROOT (train/val/test) and write a '
              'report to OUT.'),
    "synth": ("synth", "synth",
              'Simulate calibrated broadcast clips with exact ground truth (simulated data, not real).'),
    "train": ("train", "train",
              'Train a refiner on DATA (a root with train/ and val/ FIFA-layout directories with joints_3d_gt).'),
}


class _LazyGroup(_Group):
    """The commands of :data:`COMMANDS`, each imported when first needed."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted({*COMMANDS, *self.commands})

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in self.commands and name in COMMANDS:
            import importlib

            module, attr, _ = COMMANDS[name]
            self.add_command(getattr(importlib.import_module(f"fieldsdk.cli.{module}"), attr), name)
        return self.commands.get(name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """Click's command list, from :data:`COMMANDS`' one-line help where a command is not loaded."""
        names = self.list_commands(ctx)
        if not names:
            return
        limit = formatter.width - 6 - max(len(n) for n in names)
        rows = [(n, self.commands[n].get_short_help_str(limit) if n in self.commands
                 else click.Command(n, help=COMMANDS[n][2]).get_short_help_str(limit)) for n in names]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="fieldsdk")
def cli() -> None:
    """Place every player of a broadcast soccer clip in one metric 3D pitch frame."""


def main(argv: list[str] | None = None) -> None:
    cli.main(args=argv if argv is not None else sys.argv[1:], prog_name="fieldsdk")
