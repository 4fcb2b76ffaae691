"""Leaderboard submissions: one ``kite-eval`` results file of one agent + the submitter's metadata.

Every submission is treated as hostile input. :func:`validate` refuses, naming the
problem:

- files over the size limits (:data:`MAX_RESULTS_BYTES`, :data:`MAX_META_BYTES`), or not
  JSON objects;
- metadata that is not ``{"method": str, "authors": [str, ...], "paper": URL | null,
  "code": URL | null}`` (JSON Schema; the message names the field), links that are not
  ``http(s)``, control characters in names;
- results that fail ``kite-eval``'s own checks
  (:func:`kite_agents.evaluation.results.check_results`: schema, summaries that agree
  with their episodes, every cell holding exactly the protocol's seeds once);
- results that are not the benchmark: protocol other than ``grid`` or ``matrix``, seeds
  other than the canonical evaluation seeds (``kite_envs.seeds.EVAL_SEED_START`` on),
  fewer than :data:`MIN_EPISODES` per cell, env options, imported robots, cells other
  than exactly the protocol's, more or fewer than one agent;
- a duplicate (the same outcomes as a filed submission) or a re-submission (a filed
  submission on the same protocol with the same method name, or the same agent and
  checkpoint): a method has at most one grid entry and one matrix entry.

What the table shows (agent, checkpoint, suite version, date, protocol) comes from the
results file itself; the metadata only adds who and where. Submission ids are derived
(``<method slug>-<digest prefix>``), never taken from a file name, so nothing is written
outside ``leaderboard/submissions/``.
"""

from __future__ import annotations

import hashlib
import json
import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema

from kite_agents.evaluation import cells as cell_defs
from kite_agents.evaluation.results import ResultsError, check_results, outcomes
from kite_envs.seeds import EVAL_SEED_START

SUBMISSIONS_DIR = Path(__file__).with_name("submissions")
MAX_RESULTS_BYTES = 16 * 1024 * 1024
MAX_META_BYTES = 16 * 1024
MIN_EPISODES = 10
PROTOCOLS = ("grid", "matrix")

META_SCHEMA: dict[str, Any] = {
    "type": "object",
    "required": ["method", "authors", "paper", "code"],
    "additionalProperties": False,
    "properties": {
        "method": {"type": "string", "minLength": 1, "maxLength": 80},
        "authors": {"type": "array", "minItems": 1, "maxItems": 30,
                    "items": {"type": "string", "minLength": 1, "maxLength": 100}},
        "paper": {"type": ["string", "null"], "maxLength": 500},
        "code": {"type": ["string", "null"], "maxLength": 500},
    },
}
URL = re.compile(r"^https?://[A-Za-z0-9.-]+(:[0-9]{1,5})?(/[^\s\"'<>\\]*)?$")


class SubmissionError(ValueError):
    """A submission is refused; the message says why (field, cell, seed or file)."""


@dataclass(frozen=True)
class Submission:
    """A validated submission: its id, metadata and the (one-agent) results document."""

    id: str
    meta: dict[str, Any]
    results: dict[str, Any]

    @property
    def agent(self) -> dict[str, Any]:
        return self.results["agents"][0]

    @property
    def protocol(self) -> str:
        return self.results["protocol"]["kind"]


def _read_json(path: Path, limit: int, what: str) -> Any:
    path = Path(path)
    if not path.is_file():
        raise SubmissionError(f"{what} {path}: no such file")
    size = path.stat().st_size
    if size > limit:
        raise SubmissionError(f"{what} {path}: {size} bytes, over the {limit}-byte limit")
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SubmissionError(f"{what} {path}: not a UTF-8 JSON file ({err})") from None


def check_meta(meta: Any) -> dict[str, Any]:
    """The metadata, checked (see the module docstring)."""
    errors = sorted(jsonschema.Draft202012Validator(META_SCHEMA).iter_errors(meta), key=lambda e: list(e.path))
    if errors:
        field = "/".join(str(p) for p in errors[0].absolute_path) or "(top level)"
        raise SubmissionError(f"metadata field {field}: {errors[0].message}")
    for text in [meta["method"], *meta["authors"]]:
        if any(unicodedata.category(ch).startswith("C") for ch in text):
            raise SubmissionError(f"metadata: control or format characters in {text!r}")
    for field in ("paper", "code"):
        if meta[field] is not None and not URL.match(meta[field]):
            raise SubmissionError(f"metadata field {field}: {meta[field]!r} is not an http(s) URL")
    return meta


def protocol_cells(kind: str) -> set[tuple[str, str, str]]:
    cells = cell_defs.grid_cells() if kind == "grid" else cell_defs.matrix_cells()
    return {c.key for c in cells}


def check_benchmark(doc: dict[str, Any]) -> None:
    """The results are the benchmark's protocol, for one agent (module docstring)."""
    try:
        check_results(doc, where="results")
    except ResultsError as err:
        raise SubmissionError(str(err)) from None
    protocol = doc["protocol"]
    if protocol["kind"] not in PROTOCOLS:
        raise SubmissionError(f"results protocol {protocol['kind']!r}: only {' or '.join(PROTOCOLS)} runs are ranked "
                              "(kite-eval --grid or --matrix)")
    if protocol["first_seed"] != EVAL_SEED_START or protocol["train_seeds_allowed"]:
        raise SubmissionError(f"results seeds start at {protocol['first_seed']}: the leaderboard takes the canonical "
                              f"evaluation seeds from {EVAL_SEED_START}")
    if protocol["episodes_per_cell"] < MIN_EPISODES:
        raise SubmissionError(f"results: {protocol['episodes_per_cell']} episodes per cell, fewer than {MIN_EPISODES}")
    if doc["env_kwargs"]:
        raise SubmissionError(f"results env options {doc['env_kwargs']}: only the benchmark's default envs are ranked")
    if len(doc["agents"]) != 1:
        raise SubmissionError(f"results hold {len(doc['agents'])} agents; a submission is one agent "
                              "(kite-leaderboard submit --agent NAME picks one)")
    have = {(c["task"], c["source"], c["target"]) for c in doc["cells"]}
    want = protocol_cells(protocol["kind"])
    if have != want:
        missing, extra = sorted(want - have, key=str), sorted(have - want, key=str)
        raise SubmissionError(f"results cells are not the {protocol['kind']}'s: missing {missing[:3]}, extra {extra[:3]}")
    for cell in doc["cells"]:
        if cell["robot_file"] is not None:
            raise SubmissionError(f"results cell {cell['env_id']}: an imported robot file; only built-ins are ranked")


def select_agent(doc: dict[str, Any], agent: str) -> dict[str, Any]:
    """A copy of ``doc`` holding only ``agent`` (a ``kite-eval`` run of several agents)."""
    names = [a["name"] for a in doc.get("agents", [])]
    if agent not in names:
        raise SubmissionError(f"results have no agent {agent!r} (agents: {', '.join(names) or 'none'})")
    return dict(doc, agents=[a for a in doc["agents"] if a["name"] == agent],
                cells=[c for c in doc["cells"] if c["agent"] == agent])


def slug(text: str) -> str:
    """Lower-case ASCII letters, digits and '-', at most 40 characters (never empty)."""
    ascii_text = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode()
    return re.sub(r"[^a-z0-9]+", "-", ascii_text.lower()).strip("-")[:40].strip("-") or "method"


def outcome_digest(doc: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(outcomes(doc), sort_keys=True).encode()).hexdigest()


def validate(results_path: Path, meta_path: Path, agent: str | None = None,
             filed: list[Submission] | None = None) -> Submission:
    """Read and check a submission against the rules of the module docstring and the
    ``filed`` submissions (default: those in :data:`SUBMISSIONS_DIR`)."""
    meta = check_meta(_read_json(meta_path, MAX_META_BYTES, "metadata"))
    doc = _read_json(results_path, MAX_RESULTS_BYTES, "results")
    if not isinstance(doc, dict):
        raise SubmissionError(f"results {results_path}: not a JSON object")
    if agent is not None:
        doc = select_agent(doc, agent)
    check_benchmark(doc)
    digest = outcome_digest(doc)
    submission = Submission(f"{slug(meta['method'])}-{digest[:12]}", meta, doc)
    for other in load_all() if filed is None else filed:
        if outcome_digest(other.results) == digest:
            raise SubmissionError(f"duplicate: the same outcomes as submission {other.id}")
        if other.meta["method"].casefold() == meta["method"].casefold() and other.protocol == submission.protocol:
            # one entry per method and protocol: a method's grid and matrix results are two entries
            raise SubmissionError(f"re-submission: method {meta['method']!r} is already filed for the "
                                  f"{submission.protocol} as {other.id}")
        same_agent = (other.agent["name"], other.agent["checkpoint"], other.protocol) == (
            submission.agent["name"], submission.agent["checkpoint"], submission.protocol)
        if same_agent and submission.agent["checkpoint"] is not None:
            raise SubmissionError(f"re-submission: agent {submission.agent['name']!r} with checkpoint "
                                  f"{submission.agent['checkpoint'][:12]}... is already filed as {other.id}")
    return submission


def file(submission: Submission, folder: Path = SUBMISSIONS_DIR) -> Path:
    """Write a validated submission to ``folder/<id>.json`` (id derived, never a path)."""
    if not re.fullmatch(r"[a-z0-9-]{1,60}", submission.id):
        raise SubmissionError(f"submission id {submission.id!r} is not a safe file name")
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{submission.id}.json"
    path.write_text(json.dumps({"id": submission.id, "meta": submission.meta, "results": submission.results},
                               indent=1) + "\n")
    return path


def load_all(folder: Path = SUBMISSIONS_DIR) -> list[Submission]:
    """Every filed submission, re-checked (a hand-edited file is refused by name)."""
    out = []
    for path in sorted(Path(folder).glob("*.json")):
        data = _read_json(path, MAX_RESULTS_BYTES + MAX_META_BYTES, "submission")
        try:
            meta, doc = check_meta(data["meta"]), data["results"]
            check_benchmark(doc)
        except (KeyError, TypeError, SubmissionError) as err:
            raise SubmissionError(f"filed submission {path.name}: {err}") from None
        expected = f"{slug(meta['method'])}-{outcome_digest(doc)[:12]}"
        if data.get("id") != expected or path.stem != expected:
            raise SubmissionError(f"filed submission {path.name}: its id does not match its content ({expected})")
        out.append(Submission(expected, meta, doc))
    return out
