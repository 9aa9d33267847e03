"""Policy-search optimisers: ask() -> (population, dim) candidate parameter vectors out; tell(candidates, rewards) in.

Ask/tell so that the learner can send every candidate of an iteration to remote rollout workers at once and
feed the rewards back when all have answered. Rewards: larger is better (CMA-ES, which minimises, is told the
negated rewards). One iteration is exactly one ``ask()`` followed by one ``tell()`` of the same candidates.

- :class:`CEM`: cross-entropy method, a diagonal Gaussian refitted to the elites (Koganti et al., NIPS 2016
  workshop: 50 rollouts an iteration, the 5 best update the policy).
- :class:`FiniteDifference`: finite-difference policy gradient (Tamei et al., Humanoids 2011), central
  differences on each parameter (the seed's estimator) or a regression over random antithetic perturbations
  (Peters & Schaal 2008) with a chosen number of rollouts.
- :class:`CMAES`: the ``cma`` package's CMA-ES behind the same interface.

Errors: a malformed argument raises ``ValueError`` whose message starts with the argument's name
(``"rewards: nan at index 3 ..."``) and leaves the optimiser unchanged, so the learner can answer its query
with an error and keep running. A NaN (or infinite) reward from one worker refuses the whole ``tell``: the
learner re-runs that candidate (or reports a finite penalty for a failed rollout) and tells again. Dropping
the candidate instead would silently change the population (CEM's elite fraction, the finite-difference
pairs, CMA-ES's weights) and so the result.

Checkpoints: ``state_dict()`` holds everything a resumed optimiser needs, random-generator state included; a
new optimiser built with the same arguments and given ``load_state_dict(state)`` continues bit-identically to
one that was never interrupted. Taken after a ``tell`` (the usual place), the resumed optimiser's next ask()
is the one the uninterrupted run would have made; taken between ask and tell, it accepts that pending tell. The dict holds plain Python values, numpy arrays and
(for CMA-ES) pickled bytes: save it with pickle or ``torch.save``, and load only checkpoints you wrote.
"""

from __future__ import annotations

import abc
import copy
import dataclasses
import math
import pickle
import warnings
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

with warnings.catch_warnings():  # cma warns at import where matplotlib is missing (a service install): it only plots
    warnings.filterwarnings("ignore", message="Could not import matplotlib", category=UserWarning)
    import cma

STATE_VERSION = 1
"""bumped when a state_dict's layout changes; load_state_dict refuses other versions"""


@dataclasses.dataclass(frozen=True)
class Best:
    """The best candidate told so far."""

    params: np.ndarray
    """(dim,) its parameter vector (read-only)"""
    reward: float
    """its reward"""
    iteration: int
    """the iteration (0-based) whose tell contained it"""


def _as_int(name: str, value: Any, *, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    if value < low:
        raise ValueError(f"{name}: {value} < {low}")
    return int(value)


def _as_float(
    name: str, value: Any, *, low: float | None = None, high: float | None = None, open_low: bool = False
) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: {x} is not finite")
    if low is not None and (x < low or (open_low and x == low)):
        raise ValueError(f"{name}: {x} must be {'>' if open_low else '>='} {low}")
    if high is not None and x > high:
        raise ValueError(f"{name}: {x} must be <= {high}")
    return x


def _as_vector(name: str, value: ArrayLike, dim: int, *, positive: bool = False) -> np.ndarray:
    """A (dim,) float64 copy of ``value`` (a scalar is broadcast), finite, and > 0 where ``positive``."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not numeric") from None
    if a.ndim == 0:
        a = np.full(dim, float(a))
    if a.shape != (dim,):
        raise ValueError(f"{name}: shape {a.shape}, expected ({dim},) or a scalar")
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: non-finite value at index {int(np.flatnonzero(~np.isfinite(a))[0])}")
    if positive and not (a > 0).all():
        raise ValueError(f"{name}: must be > 0 (index {int(np.flatnonzero(a <= 0)[0])} is {a[a <= 0][0]})")
    return a


def _readonly(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    a.flags.writeable = False
    return a


class Optimizer(abc.ABC):
    """Ask/tell policy search over a ``dim``-vector, ``population`` candidates an iteration; larger reward is better.

    The base validates every tell, counts iterations, tracks the best candidate and owns the checkpoint format;
    a subclass draws candidates (``_ask``), updates its search distribution (``_update``) and names what it
    adds to the checkpoint (``_state`` / ``_load_state``, ``_config``).
    """

    def __init__(self, dim: int, population: int, *, max_iterations: int | None, target: float | None) -> None:
        self._dim = _as_int("dim", dim, low=1)
        self._population = _as_int("population", population, low=2)
        self.max_iterations = None if max_iterations is None else _as_int("max_iterations", max_iterations, low=0)
        """done after this many tells (None: no limit)"""
        self.target = None if target is None else _as_float("target", target)
        """done once a told reward reaches this (None: no target)"""
        self._iteration = 0
        self._best: Best | None = None
        self._asked = False  # an ask() not yet answered by a tell()

    # ---- the interface the learner uses

    @property
    def dim(self) -> int:
        """length of a parameter vector"""
        return self._dim

    @property
    def population(self) -> int:
        """candidates an iteration: rows of ask()'s array, the length tell() expects"""
        return self._population

    @property
    def iteration(self) -> int:
        """tells completed so far"""
        return self._iteration

    @property
    def best(self) -> Best | None:
        """the best candidate told so far (None before the first tell)"""
        return self._best

    @property
    @abc.abstractmethod
    def mean(self) -> np.ndarray:
        """(dim,) the current estimate of the optimum: the policy the learner would deploy now (a copy)"""

    @property
    def done(self) -> bool:
        """max_iterations reached, the target reached, or the method's own stopping test"""
        if self.max_iterations is not None and self._iteration >= self.max_iterations:
            return True
        if self.target is not None and self._best is not None and self._best.reward >= self.target:
            return True
        return self._converged()

    def ask(self) -> np.ndarray:
        """(population, dim) float64 candidates to roll out; each call draws new ones (advancing the generator)."""
        candidates = self._ask()
        self._asked = True
        return candidates

    def tell(self, candidates: ArrayLike, rewards: ArrayLike) -> None:
        """Update from the candidates of the latest ask() and their (population,) rewards (larger is better).

        Raises ValueError (naming ``candidates`` or ``rewards``) for a wrong shape or a non-finite value; the
        optimiser is then unchanged.
        """
        if not self._asked:
            raise ValueError("candidates: tell() without a preceding ask()")
        c, r = self._check_tell(candidates, rewards)
        self._update(c, r)
        self._asked = False
        i = int(np.argmax(r))  # the first of equal maxima
        if self._best is None or r[i] > self._best.reward:
            self._best = Best(_readonly(c[i]), float(r[i]), self._iteration)
        self._iteration += 1

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume bit-identically (copies; random-generator state included)."""
        b = self._best
        return {
            "version": STATE_VERSION,
            "kind": type(self).__name__,
            "dim": self._dim,
            "population": self._population,
            "config": self._config(),
            "iteration": self._iteration,
            "asked": self._asked,
            "best": None if b is None else {"params": b.params.copy(), "reward": b.reward, "iteration": b.iteration},
            **self._state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Resume from ``state_dict()`` of an optimiser of the same kind, dim, population and configuration.

        Raises ValueError naming the first mismatching field (``state.config.elites: 5 != 6``); the optimiser
        is then unchanged.
        """
        if not isinstance(state, Mapping):
            raise ValueError(f"state: expected a mapping, got {type(state).__name__}")
        mine = self.state_dict()
        for key in ("version", "kind", "dim", "population"):  # the header first: the likeliest mistake
            if state.get(key) != mine[key]:
                raise ValueError(f"state.{key}: {state.get(key)!r} != this optimiser's {mine[key]!r}")
        for key in mine:
            if key not in state:
                raise ValueError(f"state.{key}: missing")
        for key, value in mine["config"].items():
            other = state["config"].get(key)
            if not np.array_equal(np.asarray(other), np.asarray(value)):
                raise ValueError(f"state.config.{key}: {other!r} != this optimiser's {value!r}")
        iteration = _as_int("state.iteration", state["iteration"], low=0)
        b = state["best"]
        best = None if b is None else Best(_readonly(_as_vector("state.best.params", b["params"], self._dim)),
                                           float(b["reward"]), int(b["iteration"]))
        asked = state["asked"]
        if not isinstance(asked, (bool, np.bool_)):
            raise ValueError(f"state.asked: expected a bool, got {asked!r}")
        self._load_state(state)  # validates its own fields before changing anything
        self._iteration, self._best, self._asked = iteration, best, bool(asked)

    # ---- what a subclass provides

    @abc.abstractmethod
    def _ask(self) -> np.ndarray: ...

    @abc.abstractmethod
    def _update(self, candidates: np.ndarray, rewards: np.ndarray) -> None:
        """Candidates and rewards already validated: (population, dim) and (population,), finite float64."""

    @abc.abstractmethod
    def _state(self) -> dict[str, Any]: ...

    @abc.abstractmethod
    def _load_state(self, state: Mapping[str, Any]) -> None: ...

    def _config(self) -> dict[str, Any]:
        """hyper-parameters a checkpoint must agree with (plain values or arrays)"""
        return {}

    def _converged(self) -> bool:
        return False

    # ---- shared checks

    def _check_tell(self, candidates: ArrayLike, rewards: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        try:
            c = np.array(candidates, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("candidates: not a numeric array") from None
        if c.shape != (self._population, self._dim):
            raise ValueError(f"candidates: shape {c.shape}, expected ({self._population}, {self._dim})")
        if not np.isfinite(c).all():
            row = int(np.flatnonzero(~np.isfinite(c).all(axis=1))[0])
            raise ValueError(f"candidates: non-finite value in row {row}")
        try:
            r = np.array(rewards, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("rewards: not a numeric array") from None
        if r.shape != (self._population,):
            raise ValueError(f"rewards: shape {r.shape}, expected ({self._population},)")
        bad = np.flatnonzero(~np.isfinite(r))
        if bad.size:
            raise ValueError(
                f"rewards: {r[bad[0]]} at index {int(bad[0])} ({bad.size} non-finite in all); the tell is refused "
                "and the optimiser unchanged: re-run that candidate, or report a failed rollout as a finite penalty"
            )
        return c, r


def _generator(seed: int) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(_as_int("seed", seed, low=0)))


def _set_generator_state(rng: np.random.Generator, name: str, state: Any) -> None:
    if not isinstance(state, Mapping) or state.get("bit_generator") != "PCG64":
        raise ValueError(f"{name}: not a PCG64 generator state")
    rng.bit_generator.state = copy.deepcopy(dict(state))


class CEM(Optimizer):
    """Cross-entropy method with a diagonal Gaussian (Koganti et al., NIPS 2016 workshop, slide 12).

    ask() draws ``population`` candidates from N(mean, diag(std^2)); tell() keeps the ``elites`` with the
    largest rewards and refits mean := mean(elites), std := std(elites) per coordinate (the seed's
    ``mu* := mean(argmax theta_old), Sigma* := var(argmax theta_old)``; population variance, ddof 0). The
    covariance is diagonal: with 5 elites in the seed's 50 x ndims parameters a full covariance would be
    singular, and a diagonal one costs O(dim) an iteration. ``smoothing`` blends each refit with the old value
    (1: the plain refit of the seed); ``min_std`` floors every std so the search cannot collapse before it
    arrives (CEM's known premature convergence, Szita & Lorincz 2006).
    """

    def __init__(
        self,
        dim: int,
        mean0: ArrayLike,
        std0: ArrayLike,
        *,
        population: int = 50,
        elites: int = 5,
        seed: int = 0,
        min_std: float = 0.0,
        smoothing: float = 1.0,
        max_iterations: int | None = None,
        target: float | None = None,
    ) -> None:
        super().__init__(dim, population, max_iterations=max_iterations, target=target)
        self._elites = _as_int("elites", elites, low=1)
        if self._elites > self.population:
            raise ValueError(f"elites: {self._elites} > population {self.population}")
        self._min_std = _as_float("min_std", min_std, low=0.0)
        self._smoothing = _as_float("smoothing", smoothing, low=0.0, high=1.0, open_low=True)
        self._mean = _as_vector("mean0", mean0, self.dim)
        self._std = np.maximum(_as_vector("std0", std0, self.dim, positive=True), self._min_std)
        self._rng = _generator(seed)

    @property
    def mean(self) -> np.ndarray:
        return self._mean.copy()

    @property
    def std(self) -> np.ndarray:
        """(dim,) the search distribution's standard deviation per coordinate (a copy)"""
        return self._std.copy()

    @property
    def elites(self) -> int:
        return self._elites

    def _ask(self) -> np.ndarray:
        return self._mean + self._std * self._rng.standard_normal((self.population, self.dim))

    def _update(self, candidates: np.ndarray, rewards: np.ndarray) -> None:
        order = np.argsort(-rewards, kind="stable")  # ties: the earlier candidate ranks first
        elite = candidates[order[: self._elites]]
        s = self._smoothing
        self._mean = s * elite.mean(axis=0) + (1.0 - s) * self._mean
        self._std = np.maximum(s * elite.std(axis=0) + (1.0 - s) * self._std, self._min_std)

    def _config(self) -> dict[str, Any]:
        return {"elites": self._elites, "min_std": self._min_std, "smoothing": self._smoothing}

    def _state(self) -> dict[str, Any]:
        return {"rng": copy.deepcopy(self._rng.bit_generator.state), "mean": self._mean.copy(), "std": self._std.copy()}

    def _load_state(self, state: Mapping[str, Any]) -> None:
        mean = _as_vector("state.mean", state["mean"], self.dim)
        std = _as_vector("state.std", state["std"], self.dim)
        if not (std >= 0).all():  # 0 is reachable: one elite, or identical elites, with min_std 0
            raise ValueError("state.std: negative value")
        _set_generator_state(self._rng, "state.rng", state["rng"])
        self._mean, self._std = mean, std


class FiniteDifference(Optimizer):
    """Finite-difference policy gradient ascent: theta <- theta + learning_rate * g (Tamei et al., Humanoids 2011).

    Every iteration asks antithetic pairs: rows ``[theta + d_1 .. theta + d_K, theta - d_1 .. theta - d_K]``
    (population 2K), and tell() estimates the gradient g from the differences of their rewards.

    - ``method="central"`` (the seed's estimator, Koganti et al. slide 3 citing Tamei 2011):
      d_i = delta_i e_i for each of the dim parameters, g_i = (r(theta + d_i) - r(theta - d_i)) / (2 delta_i).
      2 * dim rollouts an iteration; deterministic (no random numbers).
    - ``method="random"``: ``rollouts`` (even) rollouts an iteration whatever dim is; d_k = delta * s_k with
      s_k uniform in {-1, +1}^dim, and g solves the regression d_k . g = (r(theta + d_k) - r(theta - d_k)) / 2
      by least squares (Peters & Schaal 2008, Neural Networks 21(4), "finite-difference methods":
      g_FD = (dTheta^T dTheta)^-1 dTheta^T dJ, here with antithetic pairs in place of a reference rollout, so
      no J_ref is needed and the even-order terms of the reward cancel). With
      K = rollouts / 2 >= dim independent pairs, g is the gradient up to O(delta^2); with fewer it is the
      minimum-norm estimate, the gradient projected on the span of the d_k (about K / dim of its length; with
      a scalar delta, one pair gives SPSA's direction).

    ``normalize``: step theta += learning_rate * g / |g| (learning_rate is then the step length, in parameter
    units), robust to the scale of the rewards; no step when g = 0. Otherwise theta += learning_rate * g, as
    in the seed. The last estimate is :attr:`gradient`.
    """

    def __init__(
        self,
        theta0: ArrayLike,
        *,
        delta: ArrayLike,
        learning_rate: float,
        seed: int = 0,
        method: Literal["central", "random"] = "central",
        rollouts: int | None = None,
        normalize: bool = False,
        max_iterations: int | None = None,
        target: float | None = None,
    ) -> None:
        if np.ndim(theta0) != 1 or np.shape(theta0)[0] < 1:
            raise ValueError(f"theta0: expected a non-empty vector, got shape {np.shape(theta0)}")
        dim = np.shape(theta0)[0]
        theta = _as_vector("theta0", theta0, dim)
        if method == "central":
            if rollouts is not None and rollouts != 2 * dim:
                raise ValueError(f"rollouts: the central method uses 2 * dim = {2 * dim}, got {rollouts}")
            population = 2 * dim
        elif method == "random":
            if rollouts is None:
                raise ValueError("rollouts: required by the random method")
            population = _as_int("rollouts", rollouts, low=2)
            if population % 2:
                raise ValueError(f"rollouts: {population} is odd; the random method uses antithetic pairs")
        else:
            raise ValueError(f"method: {method!r}, expected 'central' or 'random'")
        super().__init__(dim, population, max_iterations=max_iterations, target=target)
        self._method = method
        self._theta = theta
        self._delta = _as_vector("delta", delta, dim, positive=True)
        self._learning_rate = _as_float("learning_rate", learning_rate, low=0.0, open_low=True)
        if not isinstance(normalize, (bool, np.bool_)):
            raise ValueError(f"normalize: expected a bool, got {normalize!r}")
        self._normalize = bool(normalize)
        self._rng = _generator(seed)
        self._gradient: np.ndarray | None = None
        self._pending: np.ndarray | None = None  # (K, dim) the latest ask()'s perturbations d_k

    @property
    def mean(self) -> np.ndarray:
        """(dim,) theta, the current policy parameters (never rolled out itself: only theta +- d are)"""
        return self._theta.copy()

    @property
    def gradient(self) -> np.ndarray | None:
        """(dim,) the gradient estimate of the latest tell (None before the first; a copy)"""
        return None if self._gradient is None else self._gradient.copy()

    @property
    def method(self) -> str:
        return self._method

    def _ask(self) -> np.ndarray:
        if self._method == "central":
            d = np.diag(self._delta)
        else:
            signs = self._rng.integers(0, 2, size=(self.population // 2, self.dim)) * 2 - 1
            d = signs * self._delta
        self._pending = d
        return np.concatenate([self._theta + d, self._theta - d])

    def _update(self, candidates: np.ndarray, rewards: np.ndarray) -> None:
        d = self._pending
        assert d is not None  # the base refuses a tell without an ask
        # a stale or reordered batch would give a wrong gradient; the tolerance lets a float32 wire through
        tol = 1e-6 * (np.abs(self._theta) + self._delta)
        if not (np.abs(candidates - np.concatenate([self._theta + d, self._theta - d])) <= tol).all():
            raise ValueError("candidates: not the antithetic pairs theta +- d of the latest ask(), in its order")
        k = self.population // 2
        diff = (rewards[:k] - rewards[k:]) / 2
        if self._method == "central":
            g = diff / self._delta  # Tamei 2011: (r(theta + d) - r(theta - d)) / 2d
        else:
            g = np.linalg.lstsq(d, diff, rcond=None)[0]  # Peters & Schaal 2008, g_FD, antithetic pairs
        norm = float(np.linalg.norm(g))
        step = (g / norm if norm > 0 else np.zeros_like(g)) if self._normalize else g
        self._theta = self._theta + self._learning_rate * step
        self._gradient, self._pending = g, None

    def _config(self) -> dict[str, Any]:
        return {"method": self._method, "delta": self._delta.copy(), "learning_rate": self._learning_rate,
                "normalize": self._normalize}

    def _state(self) -> dict[str, Any]:
        return {
            "rng": copy.deepcopy(self._rng.bit_generator.state),
            "theta": self._theta.copy(),
            "gradient": None if self._gradient is None else self._gradient.copy(),
            "pending": None if self._pending is None else self._pending.copy(),
        }

    def _load_state(self, state: Mapping[str, Any]) -> None:
        theta = _as_vector("state.theta", state["theta"], self.dim)
        g = state["gradient"]
        gradient = None if g is None else _as_vector("state.gradient", g, self.dim)
        d = state["pending"]
        pending = None if d is None else np.array(d, dtype=np.float64)
        if pending is not None and pending.shape != (self.population // 2, self.dim):
            raise ValueError(f"state.pending: shape {pending.shape}, expected ({self.population // 2}, {self.dim})")
        _set_generator_state(self._rng, "state.rng", state["rng"])
        self._theta, self._gradient, self._pending = theta, gradient, pending


class _StandardNormal:
    """cma's ``randn`` option backed by a private generator: cma's default seeds and draws from numpy's global
    one, which would couple every optimiser (and test) in the process; this one is pickled with the strategy."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


_CMAES_OWN_OPTIONS = ("popsize", "randn", "seed", "ftarget", "verbose", "verb_disp", "verb_log")
"""cma options CMAES sets from its own arguments (ftarget: the constructor's target, in reward units)"""


class CMAES(Optimizer):
    """CMA-ES (Hansen's ``cma`` package) behind the ask/tell interface; cma minimises, so it is told -rewards.

    ``std0``: the initial step size sigma0 (a scalar), or a (dim,) per-coordinate std (then sigma0 = 1 and
    cma's ``CMA_stds`` = std0). ``population``: cma's popsize (None: its default 4 + 3 ln(dim)). ``options``:
    further cma options (``CMA_diagonal``, ``bounds``, ``tolfun``, ...), except those this class sets itself
    (popsize, randn, seed, ftarget and the verbosity ones: nothing is printed or written to disk; ``target``
    is in reward units, where cma's ftarget would be in negated ones). done also when
    cma's own termination criteria fire (``es.stop()``: tolfun, tolx, maxiter, ...). The tell must carry the
    candidates of the latest ask() (cma looks them up to recover its internal samples).
    """

    def __init__(
        self,
        mean0: ArrayLike,
        std0: ArrayLike,
        *,
        population: int | None = None,
        seed: int = 0,
        options: Mapping[str, Any] | None = None,
        max_iterations: int | None = None,
        target: float | None = None,
    ) -> None:
        if np.ndim(mean0) != 1 or np.shape(mean0)[0] < 1:
            raise ValueError(f"mean0: expected a non-empty vector, got shape {np.shape(mean0)}")
        dim = np.shape(mean0)[0]
        mean = _as_vector("mean0", mean0, dim)
        opts: dict[str, Any] = dict(options or {})
        clash = [k for k in opts if k in _CMAES_OWN_OPTIONS]
        if clash:
            raise ValueError(f"options: {clash[0]!r} is set by CMAES (use its arguments)")
        if np.ndim(std0) == 0:
            sigma0 = _as_float("std0", std0, low=0.0, open_low=True)
        else:
            opts["CMA_stds"] = _as_vector("std0", std0, dim, positive=True)
            sigma0 = 1.0
        if population is not None:
            opts["popsize"] = _as_int("population", population, low=2)
        # seed NaN: cma leaves numpy's global generator alone (it would reseed it otherwise)
        opts.update(randn=_StandardNormal(_generator(seed)), seed=np.nan, verbose=-9, verb_disp=0, verb_log=0)
        try:
            es = cma.CMAEvolutionStrategy(mean, sigma0, opts)
        except ValueError as e:
            raise ValueError(f"options: {str(e).splitlines()[0]}") from None
        super().__init__(dim, int(es.popsize), max_iterations=max_iterations, target=target)
        self._es = es

    @property
    def mean(self) -> np.ndarray:
        return np.array(self._es.result.xfavorite, dtype=np.float64)

    @property
    def sigma(self) -> float:
        """cma's current overall step size"""
        return float(self._es.sigma)

    @property
    def es(self) -> cma.CMAEvolutionStrategy:
        """the wrapped strategy, to read (driving it directly breaks this class's bookkeeping)"""
        return self._es

    def _converged(self) -> bool:
        return bool(self._es.stop())

    def _ask(self) -> np.ndarray:
        return np.array(self._es.ask(), dtype=np.float64)

    def _update(self, candidates: np.ndarray, rewards: np.ndarray) -> None:
        self._es.tell(list(candidates), (-rewards).tolist())

    def _config(self) -> dict[str, Any]:
        return {}

    def _state(self) -> dict[str, Any]:
        # the strategy's whole state, generator included; cma documents pickling as its persistence
        return {"es": self._es.pickle_dumps()}

    def _load_state(self, state: Mapping[str, Any]) -> None:
        blob = state["es"]
        if not isinstance(blob, (bytes, bytearray)):
            raise ValueError("state.es: expected pickled bytes")
        es = pickle.loads(blob)
        if not isinstance(es, cma.CMAEvolutionStrategy) or es.N != self.dim or es.popsize != self.population:
            raise ValueError("state.es: not a CMA-ES strategy of this dim and population")
        self._es = es
