"""Every command module registers itself on the app here, in the order `rctad --help` lists them."""
from rctad.cli import train
from rctad.cli.app import app

for module in (train,):
    module.register(app)
