"""``python -m kamlog`` is the ``kamlog`` command."""

from kamlog.cli import app

app(prog_name="kamlog")
