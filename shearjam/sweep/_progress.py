"""Progress bars on stderr (tqdm), or a silent stand-in with the same methods."""

import sys


class _NoBar:
    def update(self, n=1):
        pass

    def set_postfix_str(self, *args, **kwargs):
        pass

    def close(self):
        pass


def progress_bar(enabled, **kwargs):
    """A tqdm bar on stderr when ``enabled``, else an object that ignores every call."""
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm
    kwargs.setdefault("file", sys.stderr)
    return tqdm(**kwargs)
