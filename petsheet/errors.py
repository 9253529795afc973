"""User-facing errors.

A :class:`PetsheetError` is a problem with the input (a scene, a file, an option):
the command line reports it as one line and exits with status 2.  ``root_call`` and
``agree`` make a check that runs on one rank or on all fail on every rank alike.
"""


class PetsheetError(Exception):
    """Bad input: reported as a single line, exit status 2."""


class Interrupted(KeyboardInterrupt):
    """A signal stopped a solve inside a study (sweep, threshold): exit status 128 + its number.

    Parameters
    ----------
    reason : str
        The solve's reason, ``INTERRUPTED_SIGTERM`` and the like.
    """

    def __init__(self, reason: str = ""):
        import signal

        super().__init__(reason)
        try:
            self.signum = int(signal.Signals[reason.removeprefix("INTERRUPTED_")])
        except KeyError:
            self.signum = int(signal.SIGINT)


def root_call(comm, fn, *args, **kwargs):
    """Run ``fn(*args, **kwargs)`` on rank 0 only and hand its value to every rank.

    A :class:`PetsheetError` raised on rank 0 is raised on every rank, so that no
    rank waits in a collective for one that has already left.  (Any other
    exception propagates on rank 0, where the command line aborts all ranks.)

    Parameters
    ----------
    comm : mpi4py communicator
    fn : callable

    Returns
    -------
    The value ``fn`` returned on rank 0, on every rank.
    """
    value, err = None, None
    if comm.rank == 0:
        try:
            value = fn(*args, **kwargs)
        except PetsheetError as exc:
            err = str(exc)
    if comm.size > 1:
        value, err = comm.bcast((value, err), root=0)
    if err is not None:
        raise PetsheetError(err)
    return value


def agree(comm, fn, *args, **kwargs):
    """Run ``fn`` on every rank; if it raises PetsheetError on any rank, raise it on all.

    The first rank's message wins, so every rank says the same.  ``comm`` may be None (serial).
    """
    value, err = None, None
    try:
        value = fn(*args, **kwargs)
    except PetsheetError as exc:
        err = str(exc)
    if comm is not None and comm.size > 1:
        errs = [e for e in comm.allgather(err) if e is not None]
        err = errs[0] if errs else None
    if err is not None:
        raise PetsheetError(err)
    return value
