#!/usr/bin/env bash
# Mutation testing with mutmut, outside CI (it is slow): mutates the modules named, runs the
# fast tests that call each mutated function, and reports the kill ratio per module and
# every survivor. Resumable: a second run in the same MUTATION_DIR goes on where it stopped
# (a sampled run always runs its sample again). The ratios count checked mutants only.
#
#   scripts/mutation_test.sh                        # engine, posefit, write, api
#   scripts/mutation_test.sh refit_addon/core/feet.py
#   MUTATION_DIR=/tmp/m JOBS=2 MUTATION_TESTS="test_engine.py" scripts/mutation_test.sh
#   MUTATION_SAMPLE='*__mutmut_*[05]' scripts/mutation_test.sh     # every fifth mutant (by number)
#   MUTATION_SAMPLE="$(grep -o 'refit_addon[^ ]*mutmut_[0-9]*' old/report.txt)" scripts/mutation_test.sh
#                                     # several names or patterns (space-separated): re-check survivors
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY=${PYTHON:-$ROOT/.venv/bin/python}
WORK=${MUTATION_DIR:-/tmp/refit-mutation}
JOBS=${JOBS:-2}
if [ $# -gt 0 ]; then MODULES=("$@"); else
  MODULES=(refit_addon/core/engine.py refit_addon/core/posefit.py refit_addon/blender/write.py refit_addon/api.py)
fi
# The tests that run here, in one process (those that start Blender or Python processes, build
# zips, train, or edit with the shipped model for minutes are left out: a subprocess is not
# traced, so mutmut cannot pick them, and each mutant runs every test that calls its function).
TESTS=(${MUTATION_TESTS:-test_engine.py test_layering.py test_rigspace.py test_core_motion.py test_canonical.py \
  test_parts.py test_schedulers.py test_denoiser.py test_blender_api.py test_blender_write.py test_blender_ops.py})

"$PY" -m pip install --quiet "mutmut==3.10.0"
mkdir -p "$WORK"
(cd "$ROOT" && git ls-files -z | tar --null -cf - -T -) | tar -xf - -C "$WORK"   # the committed tree
{
  echo "[mutmut]"
  echo "source_paths = refit_addon/"
  echo "only_mutate ="; printf '    %s\n' "${MODULES[@]}"
  echo "also_copy ="; printf '    %s\n' blender_tests/ scripts/ blender_manifest.toml __init__.py LICENSE README.md
  echo "pytest_add_cli_args ="; printf '    %s\n' -p mutation_plugin -p no:cacheprovider
  echo "pytest_add_cli_args_test_selection ="; printf '    blender_tests/%s\n' "${TESTS[@]}"
} > "$WORK/setup.cfg"
cd "$WORK"
export REFIT_DATA=${REFIT_DATA:-$ROOT/../shared/data} PYTHONPATH="$WORK/scripts${PYTHONPATH:+:$PYTHONPATH}"
echo "mutmut run in $WORK (progress in $WORK/run.log)"
read -rd '' -a SAMPLE <<< "${MUTATION_SAMPLE:-}" || true   # split on blanks and lines, never globbed
"$PY" -m mutmut run --max-children "$JOBS" ${SAMPLE[@]+"${SAMPLE[@]}"} > run.log 2>&1 || { tail -c 3000 run.log; exit 1; }
tail -c 200 run.log | tr '\r' '\n' | tail -1
"$PY" - "${MODULES[@]}" <<'PY' | tee report.txt
"""Kill ratio per module and the survivors, from mutmut's own records (mutants/*.meta)."""
import json
import sys
from pathlib import Path

from mutmut.stats import status_by_exit_code

for module in sys.argv[1:]:
    meta = Path("mutants") / (module + ".meta")
    if not meta.exists():
        print(f"{module}: no mutants recorded")
        continue
    codes = json.loads(meta.read_text())["exit_code_by_key"]
    status = {k: status_by_exit_code.get(v, "not checked") for k, v in codes.items()}
    counts = {s: sum(v == s for v in status.values()) for s in sorted(set(status.values()))}
    tested = sum(n for s, n in counts.items() if s not in ("not checked", "skipped"))
    killed = counts.get("killed", 0) + counts.get("timeout", 0)
    print(f"{module}: {killed} of {tested} killed ({100 * killed / max(tested, 1):.1f}%); "
          + ", ".join(f"{s} {n}" for s, n in counts.items()))
    for key, s in sorted(status.items()):
        if s not in ("killed", "timeout", "not checked", "skipped"):
            print(f"    {s}: {key}")
PY
