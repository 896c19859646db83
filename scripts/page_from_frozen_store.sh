#!/bin/bash
# Rebuild docs/RESULTS.md (and the blocks README and docs quote) from a frozen copy of the record
# store, while `dthrl reproduce` jobs go on writing records into results/records.
#
#     scripts/page_from_frozen_store.sh [WORKTREE]      # default WORKTREE: ../dthrl-frozen-page
#
# A page rebuilt in place would read records that land while it is generated, and a commit of it
# would then hold records its page has not read (tests/test_results_page.py fails on that). So:
# copy the store, rebuild the page in a detached worktree of HEAD plus this checkout's uncommitted
# changes outside results/, copy the generated files back, stage exactly the copied records and the
# generated files, and run the page test in the worktree. Records that land later stay unstaged
# for the next rebuild. Run from the repository root; nothing is committed.
set -euo pipefail
root=$(git rev-parse --show-toplevel)
worktree=${1:-"$root/../dthrl-frozen-page"}
python="$root/.venv/bin/python"
cd "$root"
snapshot=$(mktemp -d)
cp -r results/records "$snapshot/records"
git worktree remove --force "$worktree" 2>/dev/null || true
git worktree add --detach "$worktree" HEAD >/dev/null
git diff HEAD -- . ':(exclude)results' > "$snapshot/changes.diff"
if [ -s "$snapshot/changes.diff" ]; then (cd "$worktree" && git apply "$snapshot/changes.diff"); fi
rm -rf "$worktree/results/records" && cp -r "$snapshot/records" "$worktree/results/records"

cd "$worktree"
OMP_NUM_THREADS=1 "$python" -c "import sys; from policies.cli import main; sys.exit(main())" \
    reproduce --store-only --no-progress --runs "$snapshot/runs" > "$snapshot/reproduce.log" 2>&1 \
    || { tail -n 20 "$snapshot/reproduce.log"; exit 1; }
generated=(README.md docs/RESULTS.md docs/baselines.md docs/mtgc_dt.md docs/figures)
for path in "${generated[@]}"; do
    if [ -d "$path" ]; then cp -r "$path/." "$root/$path/"; else cp "$path" "$root/$path"; fi
done
git status --short -uall results/records | awk '{print $2}' > "$snapshot/records.txt"

cd "$root"
if [ -s "$snapshot/records.txt" ]; then xargs -a "$snapshot/records.txt" git add --; fi
git add -- "${generated[@]}"
echo "staged $(wc -l < "$snapshot/records.txt") records and the generated page; testing it in $worktree"
cd "$worktree" && OMP_NUM_THREADS=1 "$python" -m pytest -q tests/test_results_page.py
