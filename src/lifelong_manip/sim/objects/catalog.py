"""Loading a list of objects given by built-in name or by folder."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from lifelong_manip.sim.objects.asset import ObjectAsset
from lifelong_manip.sim.objects.builtin import BUILTIN_OBJECTS, builtin_object
from lifelong_manip.sim.objects.user import load_user_object


def load_objects(names_or_folders: Iterable[str | Path]) -> list[ObjectAsset]:
    """Load objects by built-in name or from user folders.

    Parameters
    ----------
    names_or_folders : iterable of str or pathlib.Path
        Each item is a name in :data:`BUILTIN_OBJECTS` or a folder for
        :func:`load_user_object`.

    Returns
    -------
    list of ObjectAsset
        In the given order.

    Raises
    ------
    ValueError
        If an item is neither a built-in name nor an existing folder (the message lists
        the built-in names), or a folder holds no usable mesh.
    """
    assets = []
    for item in names_or_folders:
        if isinstance(item, str) and item in BUILTIN_OBJECTS:
            assets.append(builtin_object(item))
        elif Path(item).expanduser().exists():
            assets.append(load_user_object(item))
        else:
            raise ValueError(
                f"{item!s} is neither a built-in object ({', '.join(BUILTIN_OBJECTS)}) "
                "nor an existing object folder"
            )
    return assets
