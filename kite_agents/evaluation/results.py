"""Results files, the episode journal, and Wilson intervals.

A results file is JSON validated against ``results.schema.json`` (shipped beside this
module) whenever it is written (:func:`write_results`) or read (:func:`read_results`),
plus the checks a schema cannot express (:func:`check_results`): each cell's summary
agrees with its episodes, no seed appears twice in a cell, each cell holds exactly the
protocol's seeds, no (agent, task, source, target) appears twice, and every cell's agent
is listed in ``agents``.

The journal (:class:`Journal`) is a JSON-lines file beside the results file
(``results.json`` -> ``results.journal.jsonl``): a header line with the run's
configuration, then one line per finished episode, appended and flushed as it
completes, so an interrupted run loses nothing but its episodes in flight and
``kite-eval --resume`` continues it. Files are parsed as JSON only; nothing is unpickled.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import jsonschema

SCHEMA_VERSION = 1
Z95 = 1.959963984540054  # standard normal quantile at 0.975
EPISODE_FIELDS = ("seed", "success", "return", "length", "failure", "agent_ms_per_step", "error")
MEASURED_FIELDS = ("agent_ms_per_step",)  # timings: not outcomes, differ between runs


class ResultsError(ValueError):
    """A results file or journal is malformed, tampered with, or does not match the run."""


def wilson_interval(successes: int, episodes: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (95 % for the default ``z``).

    With p = successes / n::

        centre = (p + z^2 / (2n)) / (1 + z^2 / n)
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / (4 n^2))
        [lo, hi] = [centre - half, centre + half], clipped to [0, 1]

    ``episodes == 0`` gives ``(0.0, 1.0)``.
    """
    if episodes < 0 or not 0 <= successes <= max(episodes, 0):
        raise ValueError(f"need 0 <= successes <= episodes, got {successes}/{episodes}")
    if episodes == 0:
        return (0.0, 1.0)
    n, p, z2 = float(episodes), successes / episodes, z * z
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    if successes == 0:
        lo = 0.0
    if successes == episodes:
        hi = 1.0
    return (lo, hi)


def summarize(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """``{successes, episodes, errors, rate, wilson}`` of a cell's episode records."""
    n = len(episodes)
    successes = sum(1 for e in episodes if e["success"])
    lo, hi = wilson_interval(successes, n)
    return {"successes": successes, "episodes": n, "errors": sum(1 for e in episodes if e["error"] is not None),
            "rate": successes / n if n else 0.0, "wilson": [lo, hi]}


# ----------------------------------------------------------------------------- schema
_VALIDATOR: jsonschema.protocols.Validator | None = None


def schema() -> dict[str, Any]:
    """The results file's JSON Schema (draft 2020-12), as shipped in the package."""
    text = resources.files("kite_agents.evaluation").joinpath("results.schema.json").read_text()
    return json.loads(text)


def _validator() -> jsonschema.protocols.Validator:
    global _VALIDATOR
    if _VALIDATOR is None:
        cls = jsonschema.Draft202012Validator
        _VALIDATOR = cls(schema(), format_checker=cls.FORMAT_CHECKER)
    return _VALIDATOR


def _episode_validator() -> jsonschema.protocols.Validator:
    full = schema()
    sub = dict(full["$defs"]["episode"], **{"$defs": full["$defs"]})
    return jsonschema.Draft202012Validator(sub)


def check_results(doc: Any, where: str = "results") -> None:
    """Validate ``doc`` against the schema and the consistency rules of the module docstring.

    Raises:
        ResultsError: naming ``where`` and the first problem found.
    """
    errors = sorted(_validator().iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        path = "/".join(str(p) for p in err.absolute_path) or "(top level)"
        raise ResultsError(f"{where}: does not match the results schema at {path}: {err.message}")
    protocol = doc["protocol"]
    first, last = protocol["first_seed"], protocol["last_seed"]
    expected = set(range(first, last + 1))
    if len(expected) != protocol["episodes_per_cell"]:
        raise ResultsError(f"{where}: protocol seeds {first}..{last} are not {protocol['episodes_per_cell']} episodes")
    agents = [a["name"] for a in doc["agents"]]
    if len(set(agents)) != len(agents):
        raise ResultsError(f"{where}: an agent is listed twice in 'agents': {agents}")
    seen = set()
    for i, cell in enumerate(doc["cells"]):
        label = f"cell {i} ({cell['agent']}, {cell['task']} {cell['source']} -> {cell['target']})"
        key = (cell["agent"], cell["task"], cell["source"], cell["target"])
        if key in seen:
            raise ResultsError(f"{where}: {label} appears twice")
        seen.add(key)
        if cell["agent"] not in agents:
            raise ResultsError(f"{where}: {label}: agent {cell['agent']!r} is not in 'agents' ({', '.join(agents)})")
        if cell["env_id"] != f"KITE/{cell['task']}-{cell['target']}-v0":
            raise ResultsError(f"{where}: {label}: env_id {cell['env_id']!r} is not that of its task and target")
        seeds = [e["seed"] for e in cell["episodes"]]
        duplicates = sorted({s for s in seeds if seeds.count(s) > 1})
        if duplicates:
            raise ResultsError(f"{where}: {label}: duplicate seeds {duplicates}")
        if set(seeds) != expected:
            missing, extra = sorted(expected - set(seeds)), sorted(set(seeds) - expected)
            raise ResultsError(f"{where}: {label}: seeds differ from the protocol's {first}..{last} "
                               f"(missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
                               f"extra {extra[:5]}{'...' if len(extra) > 5 else ''})")
        for e in cell["episodes"]:
            if e["error"] is not None and e["success"]:
                raise ResultsError(f"{where}: {label}: seed {e['seed']} has an error yet counts as a success")
        want = summarize(cell["episodes"])
        have = cell["summary"]
        for field in ("successes", "episodes", "errors"):
            if have[field] != want[field]:
                raise ResultsError(f"{where}: {label}: summary says {field} = {have[field]} but its episodes "
                                   f"give {want[field]}")
        if not math.isclose(have["rate"], want["rate"], abs_tol=1e-12):
            raise ResultsError(f"{where}: {label}: summary rate {have['rate']} disagrees with its episodes "
                               f"({want['rate']})")
        if not all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip(have["wilson"], want["wilson"])):
            raise ResultsError(f"{where}: {label}: summary Wilson interval {have['wilson']} is not that of "
                               f"{want['successes']}/{want['episodes']} ({want['wilson']})")


def write_results(doc: dict[str, Any], path: str | Path) -> None:
    """Check ``doc`` (:func:`check_results`) and write it atomically (temp file + rename)."""
    path = Path(path)
    check_results(doc, where=f"refusing to write {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(doc, f, indent=1)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_results(path: str | Path) -> dict[str, Any]:
    """Load and check a results file (:func:`check_results`).

    Raises:
        ResultsError: not JSON, or any check fails (the message names the file).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ResultsError(f"{path}: not a JSON file ({err})") from None
    check_results(doc, where=str(path))
    return doc


def merge_results(docs: list[dict[str, Any]], replace: bool = False) -> dict[str, Any]:
    """One results document of several runs under one protocol: different agents (e.g.
    evaluated one at a time), the same agents on different cells (e.g. the grid run a task
    at a time, on several machines), or both. The merged file records each run's command.
    With ``replace``, a later document's (agent, cell) replaces the same one of an earlier
    document (cells re-run after a change), in the earlier one's place.

    Runs must agree on the suite version, the episodes and seeds per cell and the env
    options; an agent in several runs must be the same agent (name, version, options,
    privilege), and no (agent, cell) may appear twice (unless ``replace``). The merged protocol is ``grid`` or
    ``matrix`` when every agent covers exactly that protocol's cells, else ``custom``.

    Raises:
        ResultsError: fewer than two documents, or they differ in what decides outcomes.
    """
    from kite_agents.evaluation.cells import grid_cells, matrix_cells

    if len(docs) < 2:
        raise ResultsError("merge needs at least two results files")
    first = docs[0]
    same_protocol = {k: v for k, v in first["protocol"].items() if k != "kind"}
    for i, doc in enumerate(docs[1:], start=2):
        for key in ("schema_version", "suite_version", "env_kwargs"):
            if doc[key] != first[key]:
                raise ResultsError(f"results {i} differs from results 1 in {key}: {doc[key]!r} vs {first[key]!r}")
        protocol = {k: v for k, v in doc["protocol"].items() if k != "kind"}
        if protocol != same_protocol:
            raise ResultsError(f"results {i} differs from results 1 in protocol: {protocol!r} vs {same_protocol!r}")
    agents: dict[str, dict[str, Any]] = {}
    for i, doc in enumerate(docs, start=1):
        for agent in doc["agents"]:
            known = agents.get(agent["name"])
            if known is None:
                agents[agent["name"]] = dict(agent)
                continue
            differs = sorted(k for k in agent if k != "checkpoint" and agent[k] != known[k])
            if differs:
                raise ResultsError(f"agent {agent['name']!r} in results {i} differs from its earlier record in "
                                   f"{', '.join(differs)}: not the same agent")
            if agent["checkpoint"] != known["checkpoint"]:
                known["checkpoint"] = None  # one file no longer serves every cell: see each cell's
    cells, seen = [], {}
    for i, doc in enumerate(docs, start=1):
        for cell in doc["cells"]:
            key = (cell["agent"], cell["task"], cell["source"], cell["target"])
            if key in seen and seen[key][0] == i:
                raise ResultsError(f"results {i}: {cell['agent']} on {cell['task']} {cell['source']} -> "
                                   f"{cell['target']} appears twice")
            if key in seen and not replace:
                raise ResultsError(f"results {i}: {cell['agent']} on {cell['task']} {cell['source']} -> "
                                   f"{cell['target']} is already in an earlier results file (--replace: the later "
                                   "one replaces it)")
            if key in seen:
                cells[seen[key][1]] = cell
                seen[key] = (i, seen[key][1])
                continue
            seen[key] = (i, len(cells))
            cells.append(cell)
    covered = {name: {(c["task"], c["source"], c["target"]) for c in cells if c["agent"] == name} for name in agents}
    kind = "custom"
    for protocol, wanted in (("grid", grid_cells), ("matrix", matrix_cells)):
        order = [c.key for c in wanted()]
        if not first["env_kwargs"] and all(have == set(order) for have in covered.values()):
            kind = protocol  # in the protocol's cell order, agent by agent, as a run writes them
            names = list(agents)
            cells.sort(key=lambda c: (names.index(c["agent"]), order.index((c["task"], c["source"], c["target"]))))
    runs = [doc.get("run", {}) for doc in docs]
    merged = {key: first[key] for key in ("schema_version", "suite_version", "env_kwargs")}
    merged.update(protocol=dict(first["protocol"], kind=kind),
                  command=" && ".join(doc["command"] for doc in docs),
                  created=max(doc["created"] for doc in docs),
                  run={"backend": runs[0].get("backend", "local"), "workers": max(r.get("workers", 0) for r in runs),
                       "wall_s": round(sum(r.get("wall_s", 0.0) for r in runs), 1)},
                  agents=list(agents.values()), cells=cells)
    check_results(merged, where="merged results")
    return merged


def outcomes(doc: dict[str, Any]) -> dict[str, Any]:
    """What a results file says about the agents, without what differs between runs of
    the same evaluation (creation time, command line, run details, timings): two runs
    of one evaluation, on any backend and number of workers, give equal outcomes."""
    kept = {k: v for k, v in doc.items() if k not in ("created", "command", "run")}
    kept["cells"] = [dict(c, episodes=[{k: v for k, v in e.items() if k not in MEASURED_FIELDS}
                                       for e in c["episodes"]]) for c in doc["cells"]]
    return kept


# ----------------------------------------------------------------------------- journal
def journal_path(out: str | Path) -> Path:
    """``results.json`` -> ``results.journal.jsonl`` (same folder)."""
    out = Path(out)
    return out.with_name(out.stem + ".journal.jsonl")


EpisodeKey = tuple[str, str, "str | None", str, int]  # agent, task, source, target, seed


def episode_key(line: dict[str, Any]) -> EpisodeKey:
    return (line["agent"], line["task"], line["source"], line["target"], line["seed"])


class Journal:
    """Append-only JSON-lines record of a run: one header, then one line per episode.

    Use :meth:`create` for a new run or :meth:`resume` to continue one; :meth:`append`
    writes and flushes one episode line.
    """

    def __init__(self, path: Path, config: dict[str, Any], done: dict[EpisodeKey, dict[str, Any]], file) -> None:
        self.path, self.config, self.done, self._file = path, config, done, file

    @classmethod
    def create(cls, path: str | Path, config: dict[str, Any]) -> "Journal":
        """Start a new journal (an existing file is replaced) with ``config`` as its header."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        f = open(path, "w")
        f.write(json.dumps({"kite_eval_journal": SCHEMA_VERSION, "config": config}, sort_keys=True) + "\n")
        f.flush()
        return cls(path, config, {}, f)

    @classmethod
    def resume(cls, path: str | Path, config: dict[str, Any]) -> "Journal":
        """Reopen a journal whose header equals ``config`` and keep appending to it.

        A last line cut short (the process was killed while writing it) is dropped.

        Raises:
            ResultsError: no journal, a malformed line, a duplicate episode, or a
                header from a different evaluation (the message lists what differs).
        """
        path = Path(path)
        if not path.exists():
            raise ResultsError(f"nothing to resume: {path} does not exist")
        header, lines = read_journal(path)
        if header != config:
            diff = sorted(k for k in set(header) | set(config) if header.get(k) != config.get(k))
            raise ResultsError(f"{path} is the journal of a different evaluation (differs in: {', '.join(diff)}); "
                               "resume with the original command, or start afresh with --overwrite")
        done = {episode_key(line): line for line in lines}
        good = path.read_bytes()
        if good and not good.endswith(b"\n"):  # drop a torn last line before appending
            with open(path, "r+b") as f:
                f.truncate(good.rfind(b"\n") + 1)
        return cls(path, config, done, open(path, "a"))

    def append(self, line: dict[str, Any]) -> None:
        """Record one finished episode (agent, task, source, target + the episode fields)."""
        key = episode_key(line)
        if key in self.done:
            raise ResultsError(f"episode {key} is already in {self.path}")
        self.done[key] = line
        self._file.write(json.dumps(line, sort_keys=True) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_journal(path: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(header config, episode lines) of a journal; a torn last line is dropped.

    Raises:
        ResultsError: malformed header or line, a line failing the episode schema, or
            the same episode twice.
    """
    path = Path(path)
    raw = path.read_text().split("\n")
    complete = raw[:-1]  # text after the last newline is a line cut short (or empty)
    if not complete:
        raise ResultsError(f"{path}: empty journal (no header line)")
    try:
        head = json.loads(complete[0])
        header = head["config"]
        if head.get("kite_eval_journal") != SCHEMA_VERSION:
            raise KeyError("kite_eval_journal")
    except (json.JSONDecodeError, KeyError, TypeError):
        raise ResultsError(f"{path}: line 1 is not a kite-eval journal header") from None
    validator = _episode_validator()
    lines, seen = [], set()
    for number, text in enumerate(complete[1:], start=2):
        try:
            line = json.loads(text)
            fields = {k: line[k] for k in EPISODE_FIELDS}
            key = episode_key(line)
        except (json.JSONDecodeError, KeyError, TypeError):
            raise ResultsError(f"{path}: line {number} is not an episode record") from None
        errors = list(validator.iter_errors(fields))
        if errors:
            raise ResultsError(f"{path}: line {number}: {errors[0].message}")
        if key in seen:
            raise ResultsError(f"{path}: line {number}: episode {key} appears twice")
        seen.add(key)
        lines.append(line)
    return header, lines


def iter_cell_lines(lines: Iterable[dict[str, Any]], agent: str, cell_key: tuple) -> list[dict[str, Any]]:
    """The episode fields of ``lines`` for one agent and cell, by seed."""
    chosen = [ln for ln in lines if (ln["agent"], ln["task"], ln["source"], ln["target"]) == (agent, *cell_key)]
    return [{k: ln[k] for k in EPISODE_FIELDS} for ln in sorted(chosen, key=lambda ln: ln["seed"])]
