"""docs/RESULTS.md and every result block README and docs quote are what the committed record
store gives (``dthrl reproduce --store-only``): a number typed by hand, or a record committed
without regenerating the page, fails here."""

import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def rebuilt(tmp_path_factory):
    """The results page and its blocks rebuilt from the committed store alone (nothing is made)."""
    from experiments import figures, run_reproduce
    from policies.experiments.records import DEFAULT_ROOT

    def link_only(fig, path: str) -> str:
        """The path the page links a figure by, the figure not drawn: drawing the page's four took
        about 0.9 s of this fixture's 7.5 s of CPU; the tests read the page's text only, and
        tests/test_reproduce.py draws a figure of its own."""
        figures._pyplot().close(fig)
        return path

    folder = tmp_path_factory.mktemp("rebuilt")
    cwd = os.getcwd()
    os.chdir(ROOT)  # the page names the store as the command line does, relative to the checkout
    try:
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(figures, "_save_figure", link_only)
            results = run_reproduce(out=str(folder / "RESULTS.md"), runs_dir=str(folder / "runs"), progress=False,
                                    records=DEFAULT_ROOT, store_only=True)
    finally:
        os.chdir(cwd)
    return results, (folder / "RESULTS.md").read_text()


def test_the_results_page_is_what_the_record_store_gives(rebuilt):
    _, text = rebuilt
    with open(os.path.join(ROOT, "docs", "RESULTS.md")) as f:
        committed = f.read()
    assert committed == text, "docs/RESULTS.md differs from what results/records gives: run `dthrl reproduce --store-only`"


def test_every_quoted_result_block_is_what_the_record_store_gives(rebuilt):
    from experiments.blocks import quoted_blocks, quoting_pages, result_blocks

    blocks = result_blocks(rebuilt[0])
    pages = quoting_pages(ROOT)
    assert os.path.join(ROOT, "README.md") in pages  # the README's results are quoted, not typed
    for page in pages:
        with open(page) as f:
            for name, body in quoted_blocks(f.read()).items():
                assert name in blocks, f"{page}: unknown result block {name}"
                assert body == blocks[name], f"{page}: block {name} differs from the store: run `dthrl reproduce --store-only`"


def test_headroom_summary_says_ahead_or_behind_exactly_where_the_corrected_exact_test_does(rebuilt):
    """The README's verdicts per setting (``headroom_summary``) are the exact paired sign-flip test's
    on the rows' per-seed success, times the number of rows the best other row of the same
    information class was picked from, Holm-adjusted across every comparison the summary makes."""
    from experiments.blocks import headroom_adjusted, headroom_comparisons, verdict
    from experiments.seeded import information_class
    from policies.evaluation.stats import LEVEL, holm, sign_flip_p

    results = rebuilt[0]
    comparisons = headroom_comparisons(results)
    if not comparisons:
        pytest.skip("the store holds no setting with headroom")
    p = []
    for setting, key, paired in comparisons:
        h = results["headroom"][setting]
        ours = h["summary"][key]["both"]["per_seed_success"]
        other = h["summary"][paired["against"]]["both"]["per_seed_success"]
        p.append(sign_flip_p([a - b for a, b in zip(ours, other)]))
        assert paired["p"] == pytest.approx(p[-1]), (setting, key)
        own = information_class(key, h["information"][key])
        assert own == information_class(paired["against"], h["information"][paired["against"]]), (setting, key)
        rivals = [k for k in h["summary"] if not k.startswith("goal_pel") and information_class(k, h["information"][k]) == own
                  and len(h["summary"][k]["both"]["per_seed_success"]) == len(ours)]
        assert paired["picked_from"] == len(rivals), (setting, key)  # the pick's Bonferroni factor
        p[-1] = min(1.0, p[-1] * len(rivals))
    adjusted = headroom_adjusted(results)
    for (setting, key, paired), q in zip(comparisons, holm(p)):
        assert adjusted[setting, key] == pytest.approx(q)
        said = verdict(paired, q)
        assert (said != "not apart") == (q < LEVEL), (setting, key)
        assert said != ("ahead" if paired["t_interval"]["mean"] < 0 else "behind"), (setting, key)


def test_the_main_comparison_takes_best_other_within_the_information_class(rebuilt):
    """``goal_pel``'s "best other" is the best row of its own information class (distance signal,
    offline or online); the best row of any class, when another, is a comparison of its own."""
    from experiments.seeded import OURS, information_class

    seeded = rebuilt[0]["seeded"]
    if not seeded.get("paired"):
        pytest.skip("the store holds no main comparison")
    info, summary = seeded["information"], seeded["summary"]
    own = information_class(OURS, info[OURS])
    same = [k for k in summary if not k.startswith(OURS) and information_class(k, info[k]) == own]
    mean = {k: summary[k]["both"]["success"]["mean"] for k in summary}
    assert seeded["paired"]["against"] == max(same, key=mean.get) and tuple(seeded["paired"]["class"]) == own
    anywhere = max((k for k in summary if not k.startswith(OURS)), key=mean.get)
    if anywhere == seeded["paired"]["against"]:
        assert seeded.get("paired_any") is None
    else:
        assert seeded["paired_any"]["against"] == anywhere and information_class(anywhere, info[anywhere]) != own


def test_hac_online_rows_trained_in_the_symbolic_model_say_so_with_their_recorded_budget(rebuilt):
    """A HAC online row trained in the symbolic backend reads "in the noise-free symbolic model, N
    macro steps", N its runs' recorded budget (a range where the seeds' differ)."""
    from experiments.seeded import HAC_ONLINE_ROWS, hac_online_label

    assert hac_online_label("hac_online_symbolic", [100, 100]) == "HAC online, in the noise-free symbolic model, 100 macro steps"
    assert hac_online_label("hac_online_demos_symbolic", [2000, 1000]).endswith("model, 1,000-2,000 macro steps")
    assert hac_online_label("hac_online", [5]) == "HAC online"  # trained in ManiSkill: as it was
    results = rebuilt[0]
    symbolic = [row for row, (*_, backend) in HAC_ONLINE_ROWS.items()
                if backend == "symbolic" and row in results["seeded"]["runs"]]
    if not symbolic:
        pytest.skip("the store holds no HAC online row trained in the symbolic backend")
    for row in symbolic:
        steps = {results["runs"][name]["env_steps"] for name in results["seeded"]["runs"][row]}
        label = results["seeded"]["labels"][row]
        assert len(steps) == 1 and f"in the noise-free symbolic model, {steps.pop():,} macro steps" in label


def test_the_tuning_table_names_hac_online_when_only_some_of_its_rows_ran(rebuilt):
    """HAC online's tuning is shared by its rows and labelled on its own: a comparison that ran
    only the row with the demonstrations (``plan.hac_online_rows = ("hac_online_demos",)``) has no
    label for the plain row, and its tuning table still lists the candidates."""
    import copy

    from experiments.report import seeded_section
    from experiments.seeded import HAC_ONLINE

    results = copy.deepcopy(rebuilt[0])
    tuning = results["seeded"]["tuning"].get(HAC_ONLINE)
    if tuning is None:
        pytest.skip("the store holds no HAC online tuning")
    for name, table in results["seeded"].items():  # the plain row never ran: no label, table row or run of its own
        if name != "tuning" and isinstance(table, dict):
            table.pop(HAC_ONLINE, None)
    lines = seeded_section(results, "RESULTS.md", {})
    assert sum(line.startswith(f"| {tuning['label']} | `{name}`") for line in lines for name in tuning["candidates"]) == 2


def test_quoted_blocks_are_rewritten_and_unknown_ones_refused(tmp_path):
    from experiments.blocks import quoted_blocks, rewrite_quotes

    page = tmp_path / "page.md"
    page.write_text("intro\n<!-- dthrl:results compute -->\ntyped: 99 %\n<!-- /dthrl:results compute -->\nafter\n")
    assert quoted_blocks(page.read_text()) == {"compute": "typed: 99 %\n"}
    assert rewrite_quotes(str(page), {"compute": "from the store\n"})
    assert page.read_text() == "intro\n<!-- dthrl:results compute -->\nfrom the store\n<!-- /dthrl:results compute -->\nafter\n"
    assert not rewrite_quotes(str(page), {"compute": "from the store\n"})  # already so: the file is left alone
    page.write_text("<!-- dthrl:results typo -->\nx\n<!-- /dthrl:results typo -->\n")
    with pytest.raises(ValueError, match=r"page.md: unknown result block 'typo'"):
        rewrite_quotes(str(page), {"compute": "from the store\n"})


@pytest.mark.parametrize("name, section", [("objects", "generalization"), ("default", "deployment")])
def test_each_shipped_checkpoint_acts_as_the_store_chose(rebuilt, name, section):
    """Each shipped file carries the decoding rule of the row the store's choice names
    (``SkipRefused``), so ``dthrl eval --checkpoint NAME`` acts as that row was evaluated."""
    from policies.checkpoints import SHIPPED_POLICIES, policy_checkpoint
    from policies.methods.checkpoint import load_checkpoint

    shipped = (rebuilt[0].get(section) or {}).get("shipped")
    if shipped is None:
        pytest.skip(f"the store holds no choice of the {name} checkpoint")
    decoding = load_checkpoint(policy_checkpoint(name)).get("decoding") or {}
    assert bool(decoding.get("skip_refused")) == bool(shipped.get("skip_refused")), (
        f"policies/checkpoints/{SHIPPED_POLICIES[name][0]}: re-export it with the command docs/RESULTS.md gives")


# ---- prose about the page: a doc does not place on it figures the page says are pending --------
PAGE_SECTIONS = {
    "Main comparison": ("main comparison",),
    "Tuning of the main comparison": ("tuning table",),
    "Learning curves over training seeds": ("learning curves",),
    "Across simulators": ("across simulators",),
    "Settings with headroom": ("settings with headroom",),
    "The shipped default": ("shipped default", "deployment section"),
    "Zero-shot to more cubes": ("generalization section", "zero-shot"),
    "Failure reasons": ("failure reasons",),
    "Against the peer": ("peer benchmark", "benchmark against the peer", "the benchmark's"),
}
"""The start of each heading of docs/RESULTS.md -> the words by which a doc sentence names that
section (besides a link to its anchor)."""
PENDING_WORDS = ("pending", "not in the record store", "no record", "not recorded", "no run of it")
"""What a sentence says when it names a section whose figures the store does not hold yet."""


def heading_slug(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading (without the suffix of a repeated one)."""
    import re

    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _sections(page: str) -> list[tuple[str, str]]:
    """(heading, body up to the next heading) for every heading of a Markdown page."""
    out, heading, body = [], None, []
    for line in page.splitlines():
        if line.startswith("#"):
            if heading is not None:
                out.append((heading, "\n".join(body)))
            heading, body = line.lstrip("#").strip(), []
        else:
            body.append(line)
    if heading is not None:
        out.append((heading, "\n".join(body)))
    return out


def pending_sections(page: str) -> dict[str, str]:
    """The sections of ``PAGE_SECTIONS`` whose figures the page does not give -> their anchor:
    its heading is missing, or its body says the store does not hold them."""
    sections = _sections(page)
    pending = {}
    for start in PAGE_SECTIONS:
        found = [(h, body) for h, body in sections if h.startswith(start)]
        if not found or all("not in the record store" in body.lower() for _, body in found):
            pending[start] = heading_slug(found[0][0]) if found else heading_slug(start)
    return pending


def doc_sentences(text: str) -> list[str]:
    """The sentences of a Markdown page's prose: code blocks and quoted result blocks left out,
    every paragraph, list item and table row on one line, then split after . ! or ?."""
    import re

    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"<!-- dthrl:results ([\w-]+) -->.*?<!-- /dthrl:results \1 -->", "", text, flags=re.S)
    units = []
    for block in re.split(r"\n\s*\n", text):
        for unit in re.split(r"\n(?=\s*(?:[-*] |\d+\. |\|))", block):
            units.append(" ".join(unit.split()))
    return [s for u in units for s in re.split(r"(?<=[.!?])\s+(?=[A-Z`*(\[])", u) if s]


def stale_pending_claims(docs: dict, page: str) -> list[str]:
    """``path: sentence`` for each sentence of ``docs`` (path -> text) that names a section of the
    results page whose figures are pending and does not say that they are."""
    stale = []
    for start, anchor in pending_sections(page).items():
        for path, text in docs.items():
            for sentence in doc_sentences(text):
                lower = sentence.lower()
                named = f"results.md#{anchor}" in lower or (
                    "results.md" in lower and any(word in lower for word in PAGE_SECTIONS[start]))
                if named and not any(word in lower for word in PENDING_WORDS):
                    stale.append(f"{path}: {sentence}")
    return stale


def _prose_pages() -> dict:
    import glob

    paths = [os.path.join(ROOT, "README.md"), *sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))]
    out = {}
    for path in paths:
        if os.path.basename(path) != "RESULTS.md":
            with open(path) as f:
                out[os.path.relpath(path, ROOT)] = f.read()
    return out


def test_no_doc_says_pending_figures_are_on_the_page(rebuilt):
    """A sentence of README or docs that names a section of RESULTS.md whose figures the store
    does not hold yet (the page says so, or has no such section) says they are pending."""
    stale = stale_pending_claims(_prose_pages(), rebuilt[1])
    assert not stale, "these sentences place on the page figures it does not have yet:\n" + "\n".join(stale)


def test_a_sentence_placing_pending_figures_on_the_page_is_caught():
    """The check above can fail: the sentence docs/mtgc_dt.md had while the peer benchmark had no
    record is caught, by name and by anchor, and its rewrite is not."""
    page = ("# Results\n\n## Main comparison\n\n| a | b |\n\n## Against the peer: `transformers.DecisionTransformerModel`\n\n"
            "Not in the record store: the peer is not installed where the records were made.\n")
    old = ("same dropout, same optimiser; the machine's model was not recorded). The\n"
           "benchmark's figures (tokens/s, latency, machine) are in [RESULTS.md](RESULTS.md).\n")
    pending = pending_sections(page)  # the peer's section says so; the others it lacks have no figures either
    assert pending["Against the peer"] == "against-the-peer-transformersdecisiontransformermodel"
    assert "Main comparison" not in pending and "Settings with headroom" in pending
    assert stale_pending_claims({"docs/mtgc_dt.md": old}, page) == [
        "docs/mtgc_dt.md: The benchmark's figures (tokens/s, latency, machine) are in [RESULTS.md](RESULTS.md)."]
    by_anchor = "Its figures: [the page](RESULTS.md#against-the-peer-transformersdecisiontransformermodel)."
    assert len(stale_pending_claims({"x.md": by_anchor}, page)) == 1
    new = "The benchmark's figures are pending: its section of [RESULTS.md](RESULTS.md) says so."
    assert stale_pending_claims({"docs/mtgc_dt.md": new}, page) == []
    main = "The main comparison is in [RESULTS.md](RESULTS.md)."  # a section with figures: nothing to say
    assert stale_pending_claims({"x.md": main}, page) == []


STALE_UNREAD = re.compile(r"eval/with_failures30_seeded_goal_pel_norm_c0_intended(_s\d)?__symbolic__(stack|sort)__"
                          r"seeded_tune(_failures30)?__[0-9a-f]{16}\.json")
"""The store's records the page does not read: the shipped-seed choice's tuning evaluations of the
deployment row acting greedy, made before the row with refused actions skipped was the chosen one
(the choice now reads that row's ``..._skip_refused`` evaluations). Kept, not deleted: named here."""


def test_every_record_of_the_store_is_read_but_the_named_stale_ones(rebuilt):
    records = rebuilt[0]["records"]
    assert records["read"] == records["in_store"] - len(records["unread"]) and records["read"] > 2000
    assert [name for name in records["unread"] if not STALE_UNREAD.fullmatch(name)] == []
    assert len(records["unread"]) == 20  # 5 seeds x 2 tasks x with and without failures
