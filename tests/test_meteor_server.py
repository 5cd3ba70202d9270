"""The shared METEOR server (crt_core.evaluation.meteor_server): the same scores as a private METEOR process,
one server for several clients started at once, and a clear error when the server cannot start."""
from __future__ import annotations

import shutil
import threading

import pytest

from crt_core.errors import JavaError
from crt_core.evaluation import meteor_server
from crt_core.evaluation.java import Meteor
from crt_core.evaluation.meteor_server import SharedMeteor, shared_meteor_wanted

needs_java = pytest.mark.skipif(shutil.which("java") is None, reason="java is not on PATH (METEOR needs it)")

CANDIDATES = ["move the red can to the lower right box", "put the green sachet in the upper left box",
              "zebra quantum", "move the blue cup"]
REFERENCES = [["move the red can in the top left box to the lower right bin", "put the red can into the box"],
              ["pick up the green sachet and put it in the upper left box"],
              ["bring the white tissue box to the right top corner"],
              ["take the blue cup from the upper left box and place it in the bottom left one"]]


@pytest.fixture()
def private_socket(tmp_path, monkeypatch):
    """A socket of this test's own (a server of another test or job is never reused), idle after 20 s."""
    path = tmp_path / "m.sock"
    monkeypatch.setattr(meteor_server, "socket_path", lambda java: path)
    monkeypatch.setenv(meteor_server.IDLE_ENV, "20")
    return path


@needs_java
def test_the_shared_server_gives_the_private_processes_scores_to_concurrent_clients(private_socket):
    with Meteor() as private:                     # noqa: SIM117
        expected = private.score(CANDIDATES, REFERENCES)
    results, errors = [None] * 3, []

    def client(k):
        try:
            results[k] = SharedMeteor().score(CANDIDATES[k:] + CANDIDATES[:k], REFERENCES[k:] + REFERENCES[:k])
        except Exception as err:                  # noqa: BLE001  reported below
            errors.append(err)

    threads = [threading.Thread(target=client, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert results[0] == expected                                         # same numbers, exactly
    for k, (corpus, per) in enumerate(results):
        assert per == expected[1][k:] + expected[1][:k]                   # each client its own request
        assert corpus == pytest.approx(expected[0], abs=1e-9)
    assert len(list(private_socket.parent.glob("*.log"))) == 1           # one server was started, not three


def test_a_server_that_cannot_start_names_its_log(private_socket, tmp_path, monkeypatch):
    fake = tmp_path / "java"
    fake.write_text("#!/bin/sh\nexit 3\n")
    fake.chmod(0o755)
    with pytest.raises(JavaError, match=r"shared METEOR server.*m\.log"):
        SharedMeteor(java=str(fake)).score(["a"], [["a"]])


def test_the_switch_is_read_strictly(monkeypatch):
    for value, wanted in (("", False), ("0", False), ("1", True)):
        monkeypatch.setenv(meteor_server.SERVER_ENV, value)
        assert shared_meteor_wanted() is wanted
    monkeypatch.setenv(meteor_server.SERVER_ENV, "yes")
    with pytest.raises(ValueError, match="CRT_METEOR_SERVER='yes'"):
        shared_meteor_wanted()


def test_a_malformed_answer_is_a_clear_error(private_socket, tmp_path):
    import socket

    fake = tmp_path / "java"
    fake.write_text("#!/bin/sh\nexit 0\n")
    fake.chmod(0o755)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(private_socket))
    listener.listen(1)

    def answer_garbage():
        conn, _ = listener.accept()
        with conn:
            conn.recv(1 << 16)
            conn.sendall(b"not json\n")

    server = threading.Thread(target=answer_garbage)
    server.start()
    try:
        with pytest.raises(JavaError, match=r"malformed answer .*not json.*m\.log"):
            SharedMeteor(java=str(fake)).score(["a"], [["a"]])
    finally:
        server.join()
        listener.close()
