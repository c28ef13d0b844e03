"""The comedi blocks of README.md and docs/*.md (``<!-- run: comedi -->``), run as written on this
tier's real device (tools/comedi-vm); blocks with the same commands in two documents run once."""
from doccommands import tier_test

test_a_documented_comedi_block_runs_as_written = tier_test("comedi")
