"""Algorithm 1's learning step (line 2) in flight: the models re-learned from every log so far, in a
worker process, while the vehicle holds a waypoint with the current model.

The worker is forked on the ground (`start`: forking a big process in flight costs a deadline) and
runs at the lowest priority, so the control loop wins the cores. A re-learned model is flown only
if it passes its check (`model_check.refusal`); otherwise the current one stays.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import signal
from pathlib import Path

from autopilot.companion.journal import FlightJournal
from autopilot.companion.model_check import refusal
from autopilot.companion.training import retrain
from autopilot.learning.dynamics import DynamicsModel
from autopilot.learning.model_file import load_model

log = logging.getLogger(__name__)


def _relearning_worker() -> None:
    """A re-learning worker: the lowest priority, and none of the parent's signal handling. A forked
    child inherits asyncio's wakeup fd: a SIGTERM to the worker would otherwise reach the parent's
    loop as its own SIGTERM and stop the flight."""
    os.nice(19)
    logging.getLogger("autopilot").handlers.clear()  # quiet: the parent's console and journal are its own
    signal.set_wakeup_fd(-1)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it ends this worker


class Relearner:
    """Re-learns from `training_logs` plus the flight's own log (`log_path`); one model file per
    episode beside the log (FLIGHT-model1.npz, ...)."""

    def __init__(
        self, training_logs: tuple, log_path: Path, journal: FlightJournal, target_history: bool = True
    ) -> None:
        """`target_history`: re-learn models that carry the target history (as the flown one must: the
        planner's problem keeps its states for the whole flight)."""
        self.training_logs, self.log_path, self.journal = tuple(training_logs), Path(log_path), journal
        self.target_history = target_history
        self._pool = None

    def model_path(self, episode: int) -> Path:
        """The model file re-learned after `episode`."""
        return self.log_path.with_name(f"{self.log_path.stem}-model{episode + 1}.npz")

    def start(self) -> None:
        """Fork the worker now (on the ground)."""
        if self._pool is None:
            self._pool = multiprocessing.get_context("fork").Pool(1, initializer=_relearning_worker)

    def learn(self, episode: int) -> asyncio.Future:
        """Start re-learning after `episode`; the future's result is the new model file."""
        self.start()
        loop = asyncio.get_running_loop()
        future = loop.create_future()
        out = self.model_path(episode)
        job = [str(p) for p in self.training_logs] + [str(self.log_path)]
        log.info("re-learning the models from %d log(s) while hovering", len(job))

        def settle(setter, value) -> None:
            loop.call_soon_threadsafe(lambda: future.done() or setter(value))

        self._pool.apply_async(
            retrain,
            (job, str(out), episode, self.target_history),
            callback=lambda path: settle(future.set_result, path),
            error_callback=lambda e: settle(future.set_exception, e),
        )
        return future

    def adopt(self, future: asyncio.Future, episode: int) -> DynamicsModel | None:
        """The re-learned model of a finished `learn`, if it loads and passes its check; else None
        (and why, in the log)."""
        path = str(self.model_path(episode))
        try:
            model = load_model(future.result())
        except Exception as e:  # noqa: BLE001  (training failed: fly on with the current model)
            log.error("re-learning failed (%s: %s); keeping the current model", type(e).__name__, e)
            self.journal.event("model_rejected", model=path, reason=str(e))
            return None
        if (why := refusal(model)) is not None:
            log.warning("the re-learned model %s is not flown (%s); keeping the current one", path, why)
            self.journal.event("model_rejected", model=path, reason=why)
            return None
        log.info("flying with the re-learned model %s", path)
        self.journal.event("model_changed", model=path, episode=episode + 1)
        return model

    def close(self) -> None:
        """End the worker without waiting for its work (Ctrl-C during re-learning must land at once)."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool = None
