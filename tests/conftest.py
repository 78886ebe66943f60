"""Fixtures shared across the test folders."""

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """One intra-op thread, as in the evaluator process (2 spin-waiting threads on a busy
    2-core machine make tiny convolutions up to 100x slower). Used by the evaluation modules
    (``pytestmark = pytest.mark.usefixtures("one_torch_thread")``)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


#: Ray's longest socket path is ``<RAY_TMPDIR>/ray/session_<date>_<time>_<us>_<pid>/sockets/
#: plasma_store.<n>``: 71 characters after the folder, and AF_UNIX allows 107.
RAY_FOLDER_MAX = 107 - 71


@pytest.fixture(scope="module")
def ray_temp_dir(tmp_path_factory):
    """Ray's files (sessions, logs, sockets, the cluster address file) in a folder of this test
    session instead of /tmp/ray: ``RAY_TMPDIR`` for this module, so a Ray the tests start, its
    raylets and a subprocess that starts one of its own all write under it. Where pytest's
    folder is too long for Ray's socket paths (a long user name, ``--basetemp``), a short
    ``/tmp/ray-*`` folder, removed at teardown."""
    import shutil
    import tempfile
    from pathlib import Path

    made = None
    if len(str(tmp_path_factory.getbasetemp() / "ray99")) <= RAY_FOLDER_MAX:
        folder = tmp_path_factory.mktemp("ray")
    else:
        folder = made = Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RAY_TMPDIR", str(folder))
        yield folder
    if made is not None:
        shutil.rmtree(made, ignore_errors=True)
