"""Progress bars in a log (geometry.progress): a bar written to a file that is not a terminal
redraws at most every 30 s, so 1,000 updates leave a handful of redraws, and it still ends
with its summary line; on a terminal it redraws as tqdm does."""
import io

from geometry.progress import LOG_INTERVAL_S, progress_bar


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_a_bar_in_a_log_redraws_rarely_and_ends_with_its_summary():
    log = io.StringIO()
    with progress_bar(total=1000, desc="work", file=log) as bar:
        assert bar.mininterval == LOG_INTERVAL_S == 30.0
        for _ in range(1000):
            bar.update(1)
    text = log.getvalue()
    assert text.count("\r") <= 3  # the first draw and the final one (tqdm redraws with \r)
    assert "work: 100%" in text and "1000/1000" in text


def test_a_bar_on_a_terminal_is_tqdm_as_usual():
    with progress_bar(total=10, file=_Tty()) as bar:
        assert bar.mininterval == 0.1
