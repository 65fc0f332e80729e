"""`mocapbench report` prints each track's ranked board, not the whole Markdown."""

from bench.cli.report import headlines

MARKDOWN = """# mocapbench leaderboard — preset quick

Some notes.

## monocular track — box 1px

| rank | method | MPJPE mm |
|---|---|---|
| 1 | a | 10 |

### monocular: MPJPE (mm) per cell

| method | walk |
|---|---|
| a | 10 |

## multi-view track — box 1px

| rank | method | MPJPE mm |
|---|---|---|
| 1 | b | 5 |

![figure](figures/x.png)
"""


def test_the_terminal_gets_each_tracks_board_and_nothing_else():
    text = headlines(MARKDOWN)
    assert text.splitlines()[0] == "## monocular track — box 1px"
    assert "| 1 | a | 10 |" in text and "| 1 | b | 5 |" in text
    lines = text.splitlines()
    assert "per cell" not in text and "| method | walk |" not in lines  # the per-cell table stays in the file
    assert "Some notes" not in text and "figure" not in text
