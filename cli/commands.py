"""Every command module registers itself on the app here, in the order `rctad --help` lists them.
Each module imports its heavy dependencies inside its commands, so start-up stays fast."""
from rctad.cli import ablate, baseline, bench, corrupt, demo, evaluate, models, report, show, synth, train
from rctad.cli.app import app

for module in (synth, show, corrupt, train, evaluate, baseline, bench, ablate, report, demo, models):
    module.register(app)
