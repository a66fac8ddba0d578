"""The process-level loop: sessions, reconnects with backoff, and shutdown."""

from __future__ import annotations

import logging
import threading
import time
import uuid
from dataclasses import dataclass, field

from stirl_worker.envs import EnvPool, registry_env_ids
from stirl_worker.policy import PolicyStore
from stirl_worker.session import Endpoint, Identity, Outcome, Session

log = logging.getLogger(__name__)


@dataclass
class WorkerConfig:
    server: str
    worker_id: str
    max_envs: int = 8
    exit_after_disconnect_s: float | None = None  # None: keep retrying forever
    token: str | None = field(default=None, repr=False)  # a secret: kept out of repr and logs
    tls_ca: bytes | None = field(default=None, repr=False)  # PEM root certificates; None: plaintext
    tls_server_name: str | None = None  # the name to verify in the server's certificate
    backoff_initial_s: float = 0.5
    backoff_max_s: float = 10.0
    welcome_timeout_s: float = 10.0
    eval_policy_wait_s: float = 5.0


class Worker:
    def __init__(self, config: WorkerConfig) -> None:
        self.config = config
        self.incarnation = str(uuid.uuid4())  # one per process, kept across reconnects
        self.shutdown = threading.Event()
        self.policies = PolicyStore()
        self._pool = EnvPool()
        self._session: Session | None = None
        self._lock = threading.Lock()

    def request_shutdown(self) -> None:
        """Safe from signal handlers and other threads."""
        self.shutdown.set()
        with self._lock:
            session = self._session
        if session is not None:
            session.cancel()

    def run(self) -> int:
        """Runs sessions until Stop (0), shutdown (0), the server is gone too long (1) or it
        refuses the token (2)."""
        cfg = self.config
        endpoint = Endpoint(cfg.server, cfg.token, cfg.tls_ca, cfg.tls_server_name)
        identity = Identity(
            cfg.worker_id, self.incarnation, tuple(registry_env_ids()), cfg.max_envs
        )
        log.info(
            "worker %s (incarnation %s) starting, server %s (%s, %s), max %d envs",
            cfg.worker_id,
            self.incarnation,
            cfg.server,
            "TLS" if cfg.tls_ca else "plaintext",
            "with token" if cfg.token else "no token",
            cfg.max_envs,
        )
        if cfg.token and not cfg.tls_ca:
            log.warning("sending the worker token without TLS: the network path can read it")
        backoff = cfg.backoff_initial_s
        gone_since = time.monotonic()
        try:
            while not self.shutdown.is_set():
                session = Session(
                    endpoint,
                    identity,
                    self._pool,
                    self.policies,
                    self.shutdown,
                    welcome_timeout_s=cfg.welcome_timeout_s,
                    eval_policy_wait_s=cfg.eval_policy_wait_s,
                )
                with self._lock:
                    self._session = session
                if self.shutdown.is_set():
                    break
                outcome = session.run()
                with self._lock:
                    self._session = None
                if session.executor_stuck:
                    log.warning("task thread did not stop; abandoning its envs")
                    self._pool = EnvPool()
                if outcome is Outcome.STOPPED:
                    log.info("stopped by the server, exiting")
                    return 0
                if outcome is Outcome.UNAUTHORIZED:
                    return 2  # the session logged why; retrying would only hide it
                if outcome is Outcome.SHUTDOWN or self.shutdown.is_set():
                    break
                if session.welcomed:
                    backoff = cfg.backoff_initial_s
                    gone_since = time.monotonic()
                wait = backoff
                if cfg.exit_after_disconnect_s is not None:
                    left = cfg.exit_after_disconnect_s - (time.monotonic() - gone_since)
                    if left <= 0:
                        log.error(
                            "server %s unreachable for %g s, giving up",
                            cfg.server,
                            cfg.exit_after_disconnect_s,
                        )
                        return 1
                    wait = min(wait, left)
                log.info("reconnecting to %s in %.1f s", cfg.server, wait)
                if self.shutdown.wait(wait):
                    break
                backoff = min(backoff * 2, cfg.backoff_max_s)
            log.info("shutting down")
            return 0
        finally:
            self._pool.close()
