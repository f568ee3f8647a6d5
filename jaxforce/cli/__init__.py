"""Command-line interface: ``jaxforce COMMAND``; one module per command, imported only when used."""

from .main import main
