"""``python -m kamlog`` is the ``kamlog`` command."""

from kamlog.cli import app

if __name__ == "__main__":  # not when a spawned child (a live view's process) imports it
    app(prog_name="kamlog")
