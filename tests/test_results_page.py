"""docs/RESULTS.md and every result block README and docs quote are what the committed record
store gives (``dthrl reproduce --store-only``): a number typed by hand, or a record committed
without regenerating the page, fails here."""

import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def rebuilt(tmp_path_factory):
    """The results page and its blocks rebuilt from the committed store alone (nothing is made)."""
    from policies.experiments.records import DEFAULT_ROOT
    from policies.experiments.reproduce import run_reproduce

    folder = tmp_path_factory.mktemp("rebuilt")
    cwd = os.getcwd()
    os.chdir(ROOT)  # the page names the store as the command line does, relative to the checkout
    try:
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
    from policies.experiments.reproduce.blocks import quoted_blocks, quoting_pages, result_blocks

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
    on the rows' per-seed success, Holm-adjusted across every comparison the summary makes, each
    against the best other row of the same information class."""
    from policies.evaluation.stats import LEVEL, holm, sign_flip_p
    from policies.experiments.reproduce.blocks import headroom_adjusted, headroom_comparisons, verdict
    from policies.experiments.reproduce.seeded import information_class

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
        assert information_class(key, h["information"][key]) == information_class(
            paired["against"], h["information"][paired["against"]]), (setting, key)
    adjusted = headroom_adjusted(results)
    for (setting, key, paired), q in zip(comparisons, holm(p)):
        assert adjusted[setting, key] == pytest.approx(q)
        said = verdict(paired, q)
        assert (said != "not apart") == (q < LEVEL), (setting, key)
        assert said != ("ahead" if paired["t_interval"]["mean"] < 0 else "behind"), (setting, key)


def test_the_main_comparison_takes_best_other_within_the_information_class(rebuilt):
    """``goal_pel``'s "best other" is the best row of its own information class (distance signal,
    offline or online); the best row of any class, when another, is a comparison of its own."""
    from policies.experiments.reproduce.seeded import OURS, information_class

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
    from policies.experiments.reproduce.seeded import HAC_ONLINE_ROWS, hac_online_label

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
    only the row with the demonstrations (``dthrl compare --hac-online hac_online_demos``) has no
    label for the plain row, and its tuning table still lists the candidates."""
    import copy

    from policies.experiments.reproduce.report import seeded_section
    from policies.experiments.reproduce.seeded import HAC_ONLINE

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
    from policies.experiments.reproduce.blocks import quoted_blocks, rewrite_quotes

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
