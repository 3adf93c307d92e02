"""Progress bars on long loops: tqdm's where it is installed (the "progress" extra), else none."""


class _Silent:
    """A bar that shows nothing (tqdm missing or the bar off)."""

    def update(self, n=1):
        pass

    def set_postfix(self, **values):
        pass

    def close(self):
        pass


def progress_bar(iterable=None, enabled: bool = True, **options):
    """`iterable` under a tqdm bar, or without one a bar to advance by hand (`update(n)`,
    `set_postfix(**values)`, `close()`); as it is (or a silent bar) where tqdm is not installed
    or `enabled` is False. `options` go to tqdm (desc, total, initial, leave, ...)."""
    if enabled:
        try:
            from tqdm.auto import tqdm
        except ImportError:   # tqdm is optional: no bar
            enabled = False
    if not enabled:
        return _Silent() if iterable is None else iterable
    return tqdm(**options) if iterable is None else tqdm(iterable, **options)
