"""Reading an input file whole, with the messages every reader gives."""

from pathlib import Path


def read_file(path, error):
    """The bytes of the file at ``path``.

    Parameters
    ----------
    path : str or os.PathLike
    error : type
        The exception to raise (:class:`~solver.errors.MeshError` for meshes,
        :class:`~solver.errors.LandmarkError` for landmarks).

    Raises
    ------
    error
        Naming the path: no such file, not a file, cannot read it, or it is empty
        (nothing but white space).
    """
    path = Path(path)
    if not path.exists():
        raise error(f"{path}: no such file")
    if not path.is_file():
        raise error(f"{path}: not a file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise error(f"{path}: cannot read file ({e.strerror or e})") from None
    if len(data.strip()) == 0:
        raise error(f"{path}: file is empty")
    return data
