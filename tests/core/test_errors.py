"""One error line: tracebacks quoted in messages cut to their last line, length bounded."""

from clutterkit.errors import MAX_ERROR_CHARS, one_line

WORKER_MESSAGE = """Caught UserError in DataLoader worker process 0.
Original Traceback (most recent call last):
  File "/venv/lib/python3.11/site-packages/torch/utils/data/_utils/worker.py", line 349, in _worker_loop
    data = fetcher.fetch(index)
  File "/work/train/data.py", line 301, in __getitem__
    colour = read_png(path)
clutterkit.errors.UserError: D/images/000003.png: not a readable image
"""


def test_a_worker_traceback_becomes_its_context_and_its_last_line():
    assert one_line(WORKER_MESSAGE) == ("Caught UserError in DataLoader worker process 0: "
                                        "D/images/000003.png: not a readable image")


def test_line_breaks_collapse_and_long_messages_are_capped():
    assert one_line("two\n  lines\t here") == "two lines here"
    long = one_line("x" * 28_000_000)
    assert len(long) == MAX_ERROR_CHARS and long.endswith("…")
    assert one_line("short") == "short"
