"""The docs quote results files and code; these tests check every quote against its source.

* A results quote: a section of README.md, docs/*.md or the model card (a heading and the text
  under it) that names a results file (``results/...``, or a file of a named results folder) may
  show only numbers that file holds: every decimal number of the section's text, tables and
  quoted output blocks is some number of the cited files rounded to the quote's decimals. A table
  introduced as the file's table must be its rows exactly.
* A code fact: the defaults, sizes, channel counts and seed ranges the docs state are compared
  with the code they come from.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "policies" / "checkpoints" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RESULTS = ROOT / "results"

_DECIMAL = re.compile(r"(?<![\w.])[-−]?\d{1,3}(?:,\d{3})*\.\d+|(?<![\w.])[-−]?\d+\.\d+")
_CITATION = re.compile(r"results/[\w./-]+")
_QUOTABLE = {".md", ".txt", ".csv", ".json"}


CHECKPOINTS = ROOT / "policies" / "checkpoints"


def implicit_sources(name: str, heading: str) -> list[Path]:
    """Files a page quotes without naming them: the model card's numbers are those of the
    checkpoints' metadata copies, a model's section those of the models its heading names."""
    if name != "policies/checkpoints/README.md":
        return []
    named = [CHECKPOINTS / f"{model}.json" for model in re.findall(r"`([\w-]+)`", heading)]
    return [path for path in named if path.is_file()] or sorted(CHECKPOINTS.glob("*.json"))
#: Numbers of a quoting section that are not quotes: arithmetic on the quoted ones, or sizes the
#: page computes. Each is listed with the page; every other number must be in a cited file.
DERIVED = {
    "docs/design.md": {"1.2", "2.1"},  # ratios of the kernel_1024 figures of blocked-tables-ab.txt
    "docs/experiments.md": {"1.5"},  # the run time estimate of benchmarks.experiments' docstring
    "docs/calibration.md": {"2.5"},  # a default of `calibrate --spreads`
    "docs/coveragecontrol.md": {"34.1", "8.4", "51.7"},  # table sizes computed on the page, in MB
}


def _number(text: str) -> float:
    return float(text.replace("−", "-").replace(",", ""))


def _decimals(text: str) -> int:
    return len(text.split(".")[1])


def sections(text: str) -> list[tuple[str, str]]:
    """(heading, body) of every section of a markdown text, fenced code kept in its body."""
    found, heading, lines = [], "", []
    fenced = False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        if line.startswith("#") and not fenced:
            found.append((heading, "\n".join(lines)))
            heading, lines = line, []
        else:
            lines.append(line)
    found.append((heading, "\n".join(lines)))
    return found


def cited_files(text: str) -> list[Path]:
    """The results files a text names: files, and the `.md`/`.txt` files of named folders."""
    files = []
    for name in _CITATION.findall(text):
        name = name.rstrip(".,;:)")
        if re.search(r"\b[A-Z]{2,}\b", name):  # results/exploration/NAME.json: every such file
            files += [p for p in sorted(ROOT.glob(re.sub(r"\b[A-Z]{2,}\b", "*", name))) if p.suffix in _QUOTABLE]
            continue
        path = ROOT / name
        if path.is_file() and path.suffix in _QUOTABLE:
            files.append(path)
        elif path.is_dir():  # a folder's readable tables (its CSVs hold too many numbers to check against)
            files += [p for p in sorted(path.glob("*")) if p.is_file() and p.suffix in {".md", ".txt"}]
    return files


def numbers_of(files: list[Path]) -> set[float]:
    found: set[float] = set()
    for path in files:
        text = path.read_text()
        found.update(_number(t) for t in re.findall(r"[-−]?\d[\d,]*\.\d+(?:e[-+]?\d+)?|[-−]?\d+(?:e[-+]?\d+)?", text)
                     if t.replace(",", "").replace("−", "-").lstrip("-")[:1].isdigit())
    return found


def _strip_code_spans(text: str) -> str:
    """The text without inline code (commands, option values: not quotes) and without links."""
    text = re.sub(r"`[^`\n]*`", " ", text)
    return re.sub(r"\]\([^)]*\)", "]", text)


def _holds(available: set[float], token: str, percent: bool) -> bool:
    """Whether some number of a file, rounded to the token's decimals (× 100 for a percentage),
    is the token; a token without a sign also matches a negative number (a difference quoted)."""
    value, digits = _number(token), _decimals(token)
    candidates = available | ({100 * number for number in available} if percent else set())
    if not token.lstrip().startswith(("-", "−")):
        candidates = candidates | {abs(number) for number in candidates}
    return any(f"{number:.{digits}f}" == f"{value:.{digits}f}" for number in candidates)


def unquoted_numbers(text: str, name: str) -> list[str]:
    """'name heading: number ...' for every decimal of a section that none of its cited files holds."""
    problems = []
    derived = DERIVED.get(name, set())
    for heading, body in sections(text):
        files = cited_files(body) + implicit_sources(name, heading)
        if not files:
            continue
        available = numbers_of(files)
        prose = re.sub(r"```(?!\n?[a-z_]+ {2,})[^\n]*\n.*?```", " ", body, flags=re.S)  # commands, not outputs
        prose = _strip_code_spans(prose)
        for match in _DECIMAL.finditer(prose):
            token = match.group()
            if token in derived:
                continue
            if not _holds(available, token, prose[match.end():match.end() + 2].strip().startswith("%")):
                problems.append(f"{name} {heading!r}: {token} is in none of "
                                f"{[str(f.relative_to(ROOT)) for f in files]}")
    return problems


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_quoted_number_is_in_the_results_file_its_section_cites(path):
    assert unquoted_numbers(path.read_text(), str(path.relative_to(ROOT))) == []


def table_rows(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.startswith("|") and not line.startswith("|---")]


def test_the_readme_results_table_is_the_main_jobs_table():
    readme = dict(sections((ROOT / "README.md").read_text()))["## Results: paper config, 2,000 held-out episodes"]
    assert table_rows(readme) == table_rows((RESULTS / "main-heldout" / "results.md").read_text())


def test_the_perf_figures_block_is_the_perf_file():
    text = (ROOT / "docs" / "performance.md").read_text()
    block = re.search(r"```\n(env_step.*?)```", text, re.S).group(1).splitlines()
    record = [line for line in (RESULTS / "perf" / "perf.txt").read_text().splitlines() if not line.startswith("#")]
    assert block == record


@pytest.mark.parametrize(("path", "quote", "edit"), [
    ("README.md", "| -64.15 |", "| -64.16 |"),
    ("README.md", "costs 0.642 ±", "costs 0.643 ±"),
    ("docs/rl.md", "72.2 % [70.2, 74.1]", "72.2 % [70.3, 74.1]"),
    ("docs/coveragecontrol.md", "| 4.621 ± 0.401 |", "| 4.612 ± 0.401 |"),
    ("policies/checkpoints/README.md", "mean J -8.40", "mean J -8.41"),
    ("policies/checkpoints/README.md", "(mean J −60.89 ± 2.66", "(mean J −60.98 ± 2.66"),
    ("docs/performance.md", "0.154  ms per call", "0.145  ms per call"),
])
def test_the_checker_catches_an_edited_number(path, quote, edit):
    """A quoted number edited in its last digit is reported."""
    text = (ROOT / path).read_text()
    assert quote in text
    assert unquoted_numbers(text, path) == []
    problems = unquoted_numbers(text.replace(quote, edit, 1), path)
    assert problems and all(path in problem for problem in problems), problems


# ----------------------------------------------------------------------------------- code facts
def _all_docs() -> str:
    return "\n".join(path.read_text() for path in DOCS)


def _thousands(value: int) -> str:
    return f"{value:,}"


def test_seed_ranges_in_the_docs_are_the_seed_registry():
    from coverage_env import seeds

    held_out = seeds.HELD_OUT.seeds(2000)
    quoted = f"{_thousands(held_out.start)}–{_thousands(held_out.stop - 1)}"
    readme, card = (ROOT / "README.md").read_text(), (ROOT / "policies" / "checkpoints" / "README.md").read_text()
    assert f"seeds {quoted} (never used to train or choose)" in readme
    assert f"held-out set {quoted} (README table)" in card
    assert f"(seeds {quoted})" in card
    header = (RESULTS / "main-heldout" / "results.md").read_text().splitlines()[0]
    assert f"seeds {quoted}" in header
    validation = seeds.VALIDATION.seeds(2000)
    assert f"{_thousands(validation.start)}–{_thousands(validation.stop - 1)}" in card
    large = seeds.LARGE_TEST.seeds(100)
    assert f"seeds {_thousands(large.start)} .. {_thousands(large.stop - 1)}" in (ROOT / "docs" / "coveragecontrol.md").read_text()
    # every "held-out" seed range the docs name lies in the held-out or spent selection ranges
    for first, last in re.findall(r"(\d{1,3}(?:,\d{3})+)–(\d{1,3}(?:,\d{3})+)", _all_docs()):
        first, last = int(first.replace(",", "")), int(last.replace(",", ""))
        role = [r for r in (seeds.TRAINING, seeds.DAGGER, seeds.RL_TRAINING, seeds.VALIDATION, seeds.SELECTION,
                            seeds.HELD_OUT, seeds.LARGE_TEST) if r.first <= first and last < r.first + r.size]
        assert role, f"seed range {first:,}–{last:,} of the docs lies in no role of coverage_env.seeds"


def test_config_facts_in_the_docs_are_the_code():
    from coverage_env import CoverageConfig
    from coverage_env.sim import MAP_CHANNELS

    paper, large = CoverageConfig(), CoverageConfig.coveragecontrol()
    readme = (ROOT / "README.md").read_text()
    assert (f"the paper's: {paper.width:g} × {paper.length:g}, N = {paper.n_robots}, r = {paper.sensing_radius:g}, "
            f"{paper.n_peaks} peaks, T = {paper.max_cycles}") in readme
    assert (f"{large.width:g}², N = {large.n_robots}, {large.n_peaks} features, square sensor {large.sensor_size:g}, "
            f"comm range {large.comm_radius:g}, explored maps, T = {large.max_cycles}") in readme
    card = (ROOT / "policies" / "checkpoints" / "README.md").read_text()
    assert (f"`CoverageConfig()`: {paper.width:g} × {paper.length:g}, N = {paper.n_robots}, r = {paper.sensing_radius:g}, "
            f"{paper.n_peaks} peaks,\n  T = {paper.max_cycles}, `init_spread` {paper.init_spread:g}") in card
    # map observations: MAP_CHANNELS channels of obs_map_size² everywhere the docs give a shape
    size = paper.obs_map_size
    text = _all_docs()
    shapes = re.findall(r"(\d+) × (\d+) × (\d+) map", text)
    assert shapes and all(shape == (str(MAP_CHANNELS), str(size), str(size)) for shape in shapes), shapes
    boxes = re.findall(r"Box\((\d+), S, S\)|\(B, N, (\d+), S, S\)", text)
    assert boxes and all(str(MAP_CHANNELS) in box for box in boxes), boxes
    assert f"S = `obs_map_size` ({size})" in text
    assert f"(channel {MAP_CHANNELS - 1})" in text


def test_model_defaults_in_the_docs_are_the_code():
    from coverage_env import geometry
    from imitation.rl import RLConfig
    from policies.gnn import GNNConfig

    gnn, rl = GNNConfig(), RLConfig()
    card = (ROOT / "policies" / "checkpoints" / "README.md").read_text()
    assert f"with C = {gnn.shift_scale:g} (`GNNConfig.shift_scale`" in card
    assert f"p − c × {gnn.offset_scale:g}, m × {gnn.mass_scale:g}" in card
    assert (f"L = {gnn.layers} graph-filter layers of width {gnn.width}" in card
            and f"decoder with {gnn.mlp_hidden} hidden units" in card)
    cc = GNNConfig.coveragecontrol()
    text = (ROOT / "docs" / "coveragecontrol.md").read_text()
    assert f"K = {cc.k_hops} (LPAC's), L = {cc.layers}, width {cc.width}" in text
    rl_doc = (ROOT / "docs" / "rl.md").read_text()
    assert f"`--reward-scale` ({rl.reward_scale:g})" in rl_doc
    assert f"λ = {rl.lmbda:g} by default" in rl_doc
    from coverage_env import seeds

    assert rl.first_seed == seeds.RL_TRAINING.first
    assert re.search(rf"from\s+{_thousands(rl.first_seed)} by default: the range of `coverage_env.seeds.RL_TRAINING`",
                     rl_doc)
    assert rl.validation_seeds[0] == seeds.VALIDATION.first
    assert f"(`--validation-first-seed` {_thousands(rl.validation_seeds[0])}" in rl_doc
    assert geometry._LARGE_CONFIGURATION == 2**13 and "reaches 2¹³" in (ROOT / "docs" / "performance.md").read_text()


def test_docstrings_name_the_code_facts_instead_of_copying_them():
    """The channel count is named (`MAP_CHANNELS`), not written as a number, and CoverageEnv's
    docstring points at CoverageConfig instead of listing its fields (a list that drifted)."""
    from coverage_env.cli import field_docstrings as cli_docs
    from coverage_env.config import CoverageConfig
    from coverage_env.env import CoverageEnv
    from coverage_env.sim import MAP_CHANNELS

    doc = CoverageEnv.__doc__
    assert "Box(MAP_CHANNELS, obs_map_size, obs_map_size)" in doc and f"Box({MAP_CHANNELS}," not in doc
    obs_mode_doc = cli_docs(CoverageConfig)["obs_mode"]
    assert "`coverage_env.sim.MAP_CHANNELS` channels" in obs_mode_doc and "four" not in obs_mode_doc
    listed = [f.name for f in dataclasses.fields(CoverageConfig) if f"`{f.name}`, `" in doc]
    assert len(listed) < 5, f"CoverageEnv's docstring lists CoverageConfig's fields again: {listed}"


def test_reference_pages_are_short_and_carry_no_history():
    assert (ROOT / "README.md").stat().st_size <= 10_000
    history = re.compile(r"\bissues?\b|\b20\d\d-\d\d-\d\d\b|\bcommit(ted)? [0-9a-f]{7}|\bload average", re.I)
    for path in DOCS[1:]:
        assert path.stat().st_size <= 15_000, f"{path.relative_to(ROOT)}: {path.stat().st_size} bytes"
    for path in DOCS:
        found = history.findall(_strip_results_names(path.read_text()))
        assert not found, f"{path.relative_to(ROOT)} mentions {found}"


def _strip_results_names(text: str) -> str:
    return re.sub(r"results/[\w./-]+", " ", text)


def test_results_readme_names_every_quoted_file():
    listing = (RESULTS / "README.md").read_text()
    for path in DOCS:
        for cited in cited_files(path.read_text()):
            relative = cited.relative_to(RESULTS)
            assert relative.parts[0] in listing, f"{relative} is quoted by {path.name} but not in results/README.md"


def test_torch_is_pinned_once_at_the_checkpoints_version():
    import json

    pins = re.findall(r"^TORCH := torch==(\S+)$", (ROOT / "Makefile").read_text(), re.M)
    assert len(pins) == 1
    versions = {json.loads(path.read_text())["torch_version"].split("+")[0] for path in CHECKPOINTS.glob("*.json")}
    assert versions == set(pins)
    for path in [*DOCS, ROOT / "pyproject.toml", ROOT / ".ci" / "run"]:
        assert "torch==" not in path.read_text(), f"{path.relative_to(ROOT)} repeats the torch pin"
