"""Every command module registers itself on the app here, in the order `rctad --help` lists them."""
import importlib

from rctad.cli.app import app

COMMAND_MODULES = ("synth", "show", "corrupt", "train", "evaluate", "bench", "ablate", "report", "demo")

for name in COMMAND_MODULES:
    try:
        module = importlib.import_module(f"rctad.cli.{name}")
    except ModuleNotFoundError as err:
        if err.name != f"rctad.cli.{name}":
            raise
        continue  # a command whose module is not written yet
    module.register(app)
