"""One targeted speed-up of LeRobot's dataset writer, for datasets without image columns.

LeRobot 0.6.1 runs ``embed_images`` on every saved episode: a row-by-row ``datasets.map`` of
``embed_table_storage``, which returns each row unchanged unless a column holds images, audio or
videos stored as files. For our state-only episodes that map is pure overhead (80% of a Door
recording's time was spent there, measured with cProfile). :func:`skip_needless_image_embedding`
skips it exactly when it would change nothing, and calls LeRobot's own otherwise.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import datasets
from datasets.features.features import require_storage_embed


def _needs_embedding(dataset: datasets.Dataset) -> bool:
    return any(require_storage_embed(feature) for feature in dataset.features.values())


@contextlib.contextmanager
def skip_needless_image_embedding() -> Iterator[None]:
    """Within the block, LeRobot's writer embeds images only for episodes that have some."""
    from lerobot.datasets import dataset_writer

    original = dataset_writer.embed_images

    def embed_images(dataset: datasets.Dataset) -> datasets.Dataset:
        return original(dataset) if _needs_embedding(dataset) else dataset

    dataset_writer.embed_images = embed_images
    try:
        yield
    finally:
        dataset_writer.embed_images = original
