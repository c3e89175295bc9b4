"""ONNX graphs run in a child process: a capped address space, a time budget per call,
and a kill when either is exceeded.

An ONNX graph is data, but what it computes is not bounded by its size: a ``Loop`` whose
trip count comes from the observation can run for hours, and a ``ConstantOfShape`` of a
few hundred bytes can ask for gigabytes. Neither can be interrupted inside the process
that runs it (onnxruntime holds the thread in C++, and Python's signal handlers wait for
it). So the scorer never runs a submitted graph in its own process: :class:`PolicyProcess`
starts ``python -I`` with this module's :func:`child_main`, which

* caps its own address space (``RLIMIT_AS``, :attr:`scores.protocol.Limits.policy_memory_mib`;
  about 180 MiB of it is the interpreter, NumPy and onnxruntime) before it reads the graph,
  so an allocation over the cap fails inside onnxruntime and is reported as such;
* ignores ``SIGINT`` (Ctrl-C is the scorer's to handle) and dies with its parent (Linux
  ``PR_SET_PDEATHSIG``), so that no hung graph outlives a scoring run;
* writes nothing to the terminal: onnxruntime's log lines quote node names, which a
  submitter chooses, so its stdout and stderr go to ``/dev/null``;
* answers one float32 observation with one float32 action, over a pipe, in raw bytes
  (nothing is unpickled from it).

A call's budget is CPU time of the child, not wall time, so that a score never depends
on how loaded the host is: on a shared machine a 0.1 ms call can wait a quarter of a second
for a core. The parent waits on the pipe (``select``, which Ctrl-C interrupts) for the
budget; when it passes, it reads the child's CPU time since the call began
(``/proc/<pid>/stat``) and waits on while the child has used less than the budget, up to a
wall limit (:data:`WALL_FACTOR` budgets, or the caller's ``wall_s``). A child over its CPU
budget, or past the wall limit, is killed and :class:`PolicyTimeout` raised (its ``reason``
says which). Where ``/proc`` is missing, the budget is wall time. The inputs and
outputs are the same float32 arrays that an in-process session sees, through the same
session options, so the actions, and the episodes, are bit-identical to running the graph
in process. The cost is one pipe round trip per call (measured in ``scores.policy``'s
docstring).
"""

from __future__ import annotations

import json
import os
import select
import signal
import struct
import subprocess
import sys
import time

START_S = 60.0
"""Budget for starting a child: the interpreter, onnxruntime, and the session's creation
(graph optimisation included); a graph whose session takes longer is refused."""
WALL_FACTOR = 20.0
"""A call whose child has not used its CPU budget may take this many budgets of wall time
(a host too loaded to give it a core in that time fails the call as over its wall limit)."""
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_MAX_REPLY = 1 << 20
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_CHILD = (
    "import sys; sys.path.insert(0, sys.argv[1]); "
    "from cheetah3_gym.scores.sandbox import child_main; child_main(int(sys.argv[2]))"
)


class PolicyError(RuntimeError):
    """The graph failed in its process (its message is clean, one line)."""


class PolicyMemoryError(PolicyError):
    """The graph asked for more memory than its process may use."""


class PolicyTimeout(PolicyError):
    """The graph did not answer within its budget; its process has been killed.
    ``reason``: ``"cpu"`` (it used its CPU budget) or ``"wall"`` (it waited past the wall
    limit, or no CPU time could be read)."""

    def __init__(self, what: str = "", reason: str = "wall"):
        super().__init__(what)
        self.reason = reason


def _signal_name(code: int) -> str:
    try:
        return signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"


class PolicyProcess:
    """An ONNX graph (``model`` bytes) served by a child process (module docstring).

    ``validate`` also runs the graph once on a zero observation of shape ``(1, obs_dim)``
    in the child and refuses it unless it answers float32 of shape ``(1, action_dim)``."""

    def __init__(
        self,
        model: bytes,
        *,
        obs_dim: int,
        action_dim: int,
        memory_mib: int,
        start_s: float = START_S,
        validate: bool = False,
    ):
        from cheetah3_gym.scores.safety import clean_text

        self.obs_dim, self.action_dim, self.memory_mib = obs_dim, action_dim, memory_mib
        self._stat: int | None = None
        env = dict(os.environ)
        env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-I", "-c", _CHILD, _ROOT, str(os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            env=env,
            close_fds=True,
        )
        self._out = self.proc.stdout.fileno()
        header = {
            "size": len(model),
            "obs_dim": obs_dim,
            "action_dim": action_dim,
            "memory_mib": memory_mib,
            "validate": bool(validate),
        }
        try:
            self.proc.stdin.write(json.dumps(header).encode() + b"\n" + model)
            self.proc.stdin.flush()
            kind, payload = self._reply(time.monotonic() + start_s, "to start")
        except BaseException:
            self.kill()
            raise
        if kind != b"R":
            self.kill()
            text = clean_text(payload.decode("utf-8", "replace"))
            raise (PolicyMemoryError if kind == b"M" else PolicyError)(text)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        try:
            self.proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            pass
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        if self._stat is not None:
            os.close(self._stat)
            self._stat = None

    def close(self) -> None:
        """Ask the child to exit, then make sure it has."""
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(struct.pack(">I", 0))
                self.proc.stdin.flush()
                self.proc.wait(timeout=2.0)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self.kill()

    def __del__(self):
        try:
            self.kill()
        except Exception:
            pass

    def cpu_s(self) -> float | None:
        """The child's CPU time (user + system) so far, from ``/proc`` (its ``stat`` file kept
        open: one ``pread`` a call); None where it cannot be read."""
        try:
            if self._stat is None:
                self._stat = os.open(f"/proc/{self.proc.pid}/stat", os.O_RDONLY)
            fields = os.pread(self._stat, 1024, 0).rsplit(b")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / _CLK_TCK
        except (OSError, IndexError, ValueError):
            return None

    def _read(self, n: int, deadline: float, what: str, more=None) -> bytes:
        """``n`` bytes from the child by ``deadline``; when it passes, ``more()`` gives a
        later deadline, or raises :class:`PolicyTimeout` (no ``more``: the timeout)."""
        buf = bytearray()
        while len(buf) < n:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([self._out], [], [], remaining)[0]:
                if more is None:
                    raise PolicyTimeout(what)
                deadline = more()
                continue
            chunk = os.read(self._out, n - len(buf))
            if not chunk:
                try:
                    code = self.proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    self.kill()
                    code = self.proc.returncode
                how = f"killed by {_signal_name(code)}" if code < 0 else f"exit code {code}"
                raise PolicyError(
                    f"the policy's process ended ({how}): a crash, or over its memory cap of "
                    f"{self.memory_mib} MiB"
                )
            buf += chunk
        return bytes(buf)

    def _reply(self, deadline: float, what: str, more=None) -> tuple[bytes, bytes]:
        head = self._read(5, deadline, what, more)
        kind, n = head[:1], struct.unpack(">I", head[1:])[0]
        if n > _MAX_REPLY:
            raise PolicyError(f"the policy's process answered {n} bytes: expected at most {_MAX_REPLY}")
        return kind, self._read(n, deadline, what, more)

    def run(self, x, timeout: float, wall_s: float | None = None):
        """The graph's ``action`` for float32 ``x`` of shape ``(1, obs_dim)``: float32 of
        shape ``(1, action_dim)``, within ``timeout`` seconds of the child's CPU time and
        ``wall_s`` of wall time (default ``WALL_FACTOR × timeout``), else
        :class:`PolicyTimeout` (and the child is killed)."""
        import numpy as np

        from cheetah3_gym.scores.safety import clean_text

        data = np.ascontiguousarray(x, dtype=np.float32).tobytes()
        t0, c0 = time.monotonic(), self.cpu_s()
        hard = t0 + (WALL_FACTOR * timeout if wall_s is None else max(wall_s, 0.0))

        def more() -> float:
            now, c1 = time.monotonic(), self.cpu_s()
            if c0 is None or c1 is None or now >= hard:
                raise PolicyTimeout("call", "wall")
            used = c1 - c0
            if used >= timeout:
                raise PolicyTimeout("call", "cpu")
            # Wait for the CPU time the child has left (at least one clock tick).
            return min(hard, now + max(timeout - used, 1.0 / _CLK_TCK))

        try:
            self.proc.stdin.write(struct.pack(">I", len(data)) + data)
            self.proc.stdin.flush()
            kind, payload = self._reply(min(t0 + timeout, hard), "call", more)
        except BrokenPipeError:
            self.kill()
            raise PolicyError("the policy's process ended before the call") from None
        except BaseException:  # a timeout, Ctrl-C, a crash: the child's state is unknown
            self.kill()
            raise
        if kind == b"A":
            return np.frombuffer(payload, dtype=np.float32).reshape(1, self.action_dim)
        text = clean_text(payload.decode("utf-8", "replace"))
        raise (PolicyMemoryError if kind == b"M" else PolicyError)(text)


# --- the child ----------------------------------------------------------------------------


def _send(out, kind: bytes, payload: bytes) -> None:
    out.write(kind + struct.pack(">I", len(payload)) + payload)
    out.flush()


def _is_memory_error(e: BaseException) -> bool:
    text = str(e)
    return isinstance(e, MemoryError) or any(
        s in text for s in ("Failed to allocate memory", "bad_alloc", "bad allocation", "std::bad_array")
    )


def _read_exact(f, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = f.read(n - len(buf))
        if not chunk:
            os._exit(0)  # the parent is gone
        buf += chunk
    return bytes(buf)


#: The execution providers every policy session uses.
PROVIDERS = ["CPUExecutionProvider"]


def session_options(ort):
    """The session options of every policy session: one thread, sequential execution, no
    log. The scorer's child and ``scores.policy.InProcessPolicy`` both use them, so that
    one graph gives the same actions, bit for bit, in either."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.log_severity_level = 4
    return opts


def child_main(parent_pid: int) -> None:
    """The child's loop (module docstring). Requests on stdin: a JSON header line and the
    graph's bytes, then frames of a 4-byte length and float32 observation bytes (length 0:
    exit). Replies on the original stdout: one kind byte (``R`` ready, ``A`` action, ``E``
    error, ``M`` memory), a 4-byte length, the payload."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        os._exit(0)
    inp = os.fdopen(0, "rb", buffering=0)
    out = os.fdopen(os.dup(1), "wb")
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # anything printed (onnxruntime's log) goes nowhere
    os.dup2(devnull, 2)
    header = json.loads(inp.readline())
    model = _read_exact(inp, int(header["size"]))
    obs_dim, action_dim = int(header["obs_dim"]), int(header["action_dim"])
    import numpy as np
    import onnxruntime as ort

    try:
        import resource

        cap = int(header["memory_mib"]) << 20
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    except (ImportError, ValueError, OSError):
        pass
    ort.set_default_logger_severity(4)
    try:
        session = ort.InferenceSession(model, sess_options=session_options(ort), providers=PROVIDERS)
        del model
    except BaseException as e:
        kind = b"M" if _is_memory_error(e) else b"E"
        _send(out, kind, f"onnxruntime cannot load the graph: {e}".encode("utf-8", "replace"))
        return
    if header["validate"]:
        try:
            y = session.run(["action"], {"obs": np.zeros((1, obs_dim), dtype=np.float32)})[0]
        except BaseException as e:
            kind = b"M" if _is_memory_error(e) else b"E"
            _send(
                out,
                kind,
                f"the graph fails on a zero observation of shape (1, {obs_dim}): {e}".encode(
                    "utf-8", "replace"
                ),
            )
            return
        y = np.asarray(y)
        if y.dtype != np.float32 or y.shape != (1, action_dim):
            _send(
                out,
                b"E",
                f"on an observation of shape (1, {obs_dim}) the graph returns {y.dtype} of shape "
                f"{y.shape}: expected float32 of shape (1, {action_dim})".encode(),
            )
            return
    _send(out, b"R", b"")
    while True:
        (n,) = struct.unpack(">I", _read_exact(inp, 4))
        if n == 0:
            return
        x = np.frombuffer(_read_exact(inp, n), dtype=np.float32).reshape(1, obs_dim)
        try:
            y = np.asarray(session.run(["action"], {"obs": x})[0])
        except BaseException as e:
            _send(
                out, b"M" if _is_memory_error(e) else b"E", f"the graph fails: {e}".encode("utf-8", "replace")
            )
            continue
        if y.dtype != np.float32 or y.size != action_dim:
            _send(
                out,
                b"E",
                f"the graph returns {y.dtype} of shape {y.shape}: expected float32 of shape "
                f"(1, {action_dim})".encode(),
            )
            continue
        _send(out, b"A", y.tobytes())
