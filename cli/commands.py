"""Every command module registers itself on the app (`register`), in the order `rctad --help` lists
them. Each module imports its heavy dependencies inside its commands, so start-up stays fast."""
import typer

from rctad.cli import ablate, baseline, bench, corrupt, demo, drive, evaluate, models, report, show, synth, train


def register(app: typer.Typer) -> None:
    for module in (synth, show, corrupt, train, evaluate, baseline, drive, bench, ablate, report, demo, models):
        module.register(app)
