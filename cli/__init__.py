"""The typer command-line interface: parse, call the library, print. No logic lives here."""
