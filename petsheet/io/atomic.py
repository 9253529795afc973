"""The one route by which a result file is written or changed: a temporary file, renamed.

Every command that writes a result (``run``, its checkpoints, ``sweep`` points and
summaries) or adds a group to one (``analyze``, ``stability``, ``run
--check-stability``, ``run --escape``) and ``export`` goes through
:func:`atomic_write`:

1. rank 0 names a temporary file ``PATH.tmpPID`` beside ``PATH``; to change an
   existing file it first copies it there (``copy_file_range``: a reflink where
   the filesystem offers one, an in-kernel copy otherwise) and reserves the space
   the change will take (``posix_fallocate``), so that a full disk is found before
   HDF5 writes anything (HDF5 left in the middle of a failed write may crash the
   process when it is closed);
2. every rank writes its part into the temporary file; after each collective step
   the ranks compare their errors (:class:`Guard`), so a failure on one rank stops
   them all at the same point;
3. after a barrier rank 0 renames the temporary file over ``PATH`` (``os.replace``:
   atomic within a filesystem).

A reader therefore sees the old file or the new one, never a half-written one.  Any
failure removes the temporary file, leaves ``PATH`` as it was and is one line
(:class:`~petsheet.errors.PetsheetError`) on every rank.  If the output directory
has vanished while a run was solving, it is created again (or, if it cannot be,
the file goes to the working directory) and the log says where.
"""
from __future__ import annotations

import errno
import os
import re

from ..errors import PetsheetError
from ..log import get_logger

log = get_logger(__name__)

#: HDF5 metadata per object (group or dataset header, B-tree node), a generous bound.
OBJECT_BYTES = 4096
#: Space kept free beyond the estimate (superblock, heaps, the free-space manager).
SLACK_BYTES = 64 * 1024


class WriteFailed(Exception):
    """A write into the temporary file failed (on some rank); the message is one line."""


def temp_name(path: str) -> str:
    """The temporary name a result is written to before it is renamed into place."""
    return f"{path}.tmp{os.getpid()}"


def reason(exc: BaseException, tmp: str | None = None, path: str | None = None) -> str:
    """One line saying why a write failed: the system's words for its errno, else the first line.

    HDF5 reports a failed ``write()`` in a long message holding ``errno = N``; the
    temporary file's name, an implementation detail, is replaced by the target's.
    """
    code = getattr(exc, "errno", None)
    text = str(exc)
    if not code:
        found = re.search(r"errno = (\d+)", text)
        code = int(found.group(1)) if found else None
    if code:
        return os.strerror(code)
    line = (text.strip().splitlines() or [type(exc).__name__])[0]
    return line.replace(tmp, path) if tmp and path else line


def copy_file(src: str, dst: str) -> None:
    """Copy ``src`` to a new file ``dst`` in the kernel (a reflink where the filesystem can)."""
    with open(src, "rb") as fi, open(dst, "xb") as fo:
        n = os.fstat(fi.fileno()).st_size
        done = 0
        try:
            while done < n:
                k = os.copy_file_range(fi.fileno(), fo.fileno(), n - done)
                if k == 0:
                    break
                done += k
        except OSError as exc:
            if exc.errno not in (errno.EXDEV, errno.ENOSYS, errno.EOPNOTSUPP, errno.EINVAL):
                raise
            import shutil

            fi.seek(done)
            fo.seek(done)
            shutil.copyfileobj(fi, fo, 1 << 20)


def reserve(path: str, nbytes: int) -> None:
    """Allocate ``nbytes`` beyond the end of ``path`` (HDF5 truncates the file to its data on close)."""
    if nbytes <= 0:
        return
    fd = os.open(path, os.O_RDWR)
    try:
        os.posix_fallocate(fd, os.fstat(fd).st_size, int(nbytes))
    except OSError as exc:
        if exc.errno in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):  # no fallocate: count free space
            st = os.statvfs(path)
            if st.f_bavail * st.f_frsize < nbytes:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)) from None
        else:
            raise
    finally:
        os.close(fd)


def hdf5_bytes(arrays, n_objects: int = 0) -> int:
    """An upper estimate of the bytes HDF5 needs for ``arrays`` and ``n_objects`` more objects."""
    import numpy as np

    arrays = list(arrays)
    data = sum(int(np.asarray(a).nbytes) for a in arrays)
    return data + OBJECT_BYTES * (len(arrays) + n_objects) + SLACK_BYTES


def _directory_for(path: str) -> str:
    """``path``, or where it now goes if its directory vanished (created again, or the working directory)."""
    d = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(d):
        return path
    try:
        os.makedirs(d, exist_ok=True)
        log.warning("the output directory %r vanished: created it again for %r", d, path)
        return path
    except OSError as exc:
        alt = os.path.join(os.getcwd(), os.path.basename(path))
        if os.path.exists(alt):
            raise PetsheetError(f"output {path!r}: its directory {d!r} vanished and cannot be created again "
                                f"({exc.strerror}); {alt!r} exists, so nothing was written there") from None
        log.warning("the output directory %r vanished and cannot be created again (%s): writing %r instead",
                    d, exc.strerror, alt)
        return alt


class Guard:
    """Run the collective steps of a write so that a failure on one rank stops every rank there.

    ``step(fn, *args)`` calls ``fn`` on this rank and then compares the ranks' errors
    (one small allgather per step); if any rank failed, every rank raises
    :class:`WriteFailed` with the first rank's reason.
    """

    def __init__(self, comm=None):
        self.comm = comm if comm is not None and comm.size > 1 else None

    def step(self, fn, *args, **kwargs):
        value, err = None, None
        try:
            value = fn(*args, **kwargs)
        except WriteFailed as exc:
            err = str(exc)
        except (OSError, RuntimeError, ValueError, TypeError, KeyError) as exc:  # h5py's errors
            err = reason(exc)
        if self.comm is not None:
            errs = [e for e in self.comm.allgather(err) if e is not None]
            err = errs[0] if errs else None
        if err is not None:
            raise WriteFailed(err)
        return value


def atomic_write(path: str, write, comm=None, *, change: bool = False, need: int = 0,
                 what: str = "output", keep_on_rename_failure: bool = True, temp=temp_name) -> str:
    """Write ``path`` by way of a temporary file, renamed when complete (collective over ``comm``).

    Parameters
    ----------
    path : str
        The file written (``change``: the existing file changed).
    write : callable
        ``write(tmp)`` writes (or, with ``change``, edits) the temporary file, on
        every rank of ``comm``; it raises :class:`WriteFailed` (through
        :class:`Guard`), OSError or h5py's RuntimeError on failure.
    comm : mpi4py communicator, optional
        The ranks writing together (None: this process alone).
    change : bool
        Start from a copy of ``path`` (adding a group to a result).
    need : int
        Bytes the write will add (reserved before it starts).
    what : str
        How the message names the file.
    keep_on_rename_failure : bool
        A complete temporary file that cannot be renamed stays (the error names it).
    temp : callable
        The temporary file's name for a target (default :func:`temp_name`).

    Returns
    -------
    str
        The name written: ``path``, or the working directory's file of that name when
        ``path``'s directory vanished and could not be created again.
    """
    from .reader import agree

    rank0 = comm is None or comm.rank == 0
    size = comm.size if comm is not None else 1

    def prepare():
        target = path if change else _directory_for(path)
        tmp = temp(target)
        try:
            if change:
                copy_file(path, tmp)
                reserve(tmp, need)
            else:
                with open(tmp, "wb"):
                    pass
                reserve(tmp, need)
                os.truncate(tmp, 0)  # the space is there; HDF5 creates the file from scratch
        except OSError as exc:
            _remove(tmp)
            raise PetsheetError(f"{what} {path!r}: not written ({reason(exc)}); "
                                + ("the file is unchanged" if change else "nothing was changed")) from None
        return target, tmp

    if size > 1:
        names = agree(comm, lambda: prepare() if rank0 else None)
        target, tmp = comm.bcast(names, root=0)
    else:
        target, tmp = prepare()
    err = None
    try:
        write(tmp)
    except (WriteFailed, OSError, RuntimeError, ValueError) as exc:
        err = str(exc) if isinstance(exc, WriteFailed) else reason(exc, tmp, target)
    if size > 1:
        errs = [e for e in comm.allgather(err) if e is not None]
        err = errs[0] if errs else None
    if err is not None:
        if rank0:
            _remove(tmp)
        raise PetsheetError(f"{what} {path!r}: not written ({err}); "
                            + ("the file is unchanged" if change else "nothing was changed"))
    if size > 1:
        comm.Barrier()

    def rename():
        try:
            os.replace(tmp, target)
        except OSError as exc:
            if not keep_on_rename_failure:
                _remove(tmp)
                raise PetsheetError(f"{what} {target!r}: cannot move the finished file into place "
                                    f"({exc.strerror})") from None
            raise PetsheetError(f"{what} {target!r}: cannot move the finished file into place "
                                f"({exc.strerror}); the result is kept in {tmp!r}") from None

    agree(comm, lambda: rename() if rank0 else None)
    return target


def _remove(p: str) -> None:
    try:
        os.remove(p)
    except OSError:
        pass
