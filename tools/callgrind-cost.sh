#!/usr/bin/env bash
# callgrind-cost.sh: the instruction cost of the lockstep loop, per daemon and per tick, and of
# one `Controller::step`, counted by valgrind's callgrind. docs/cost.md has the figures and the
# commands.
#
# What it measures. It runs the real loop, `controller-daemon` and `plant-daemon` over iceoryx2
# in lockstep (no clock: the plant waits for every command), both daemons under
# `valgrind --tool=callgrind`, for TICKS1 (default 2000) and TICKS2 (default 4000) ticks. For
# each daemon it reads the whole process's instruction count (Ir: every thread, from exec to
# exit, the files written at the end included) and prints
#   - the TICKS1- and TICKS2-tick totals,
#   - the marginal cost per tick, (Ir_TICKS2 - Ir_TICKS1) / (TICKS2 - TICKS1): start-up, config,
#     handshake and teardown cancel out; what is left is what each further tick costs (the
#     tick itself, its share of the status lines, its row of the CSV written at the end);
# and, from the controller's profiles, the inclusive Ir of the function matching STEP_FN
# (default `Controller::step`, whatever crate or module it lives in) divided by its number of
# calls. Instruction counts do not depend on the machine's speed, so before/after comparisons
# hold on a busy VM; what still varies a little from run to run is listed in docs/cost.md.
#
# How. Whichever daemon starts first polls for its peer (every 1 ms) for as long as the peer
# takes to start under valgrind, which depends on the machine's load. So each daemon is measured
# in a run where it is started second, once its peer says it is waiting (READY_CONTROLLER /
# READY_PLANT on the peer's stderr): for each length, run `c` starts the controller first and
# gives the plant's profile, run `p` starts the plant first and gives the controller's. Every run
# has its own loop name and its own iceoryx2 root and prefix (FUZZLOOP_IOX_ROOT /
# FUZZLOOP_IOX_PREFIX) in the scratch directory, so it meets no other loop on the machine. A run
# counts only if both daemons exit 0 and both JSON summaries say "mode": "lockstep" with the
# planned number of ticks. The Controller::step figure is read from the callgrind file itself
# (the calls= records of every call site of the matching function, and the inclusive cost
# recorded with each; the same figure as `--toggle-collect='*Controller::step'` gives), so no
# symbol is needed up front; a function inlined into its caller has no calls of its own and is
# reported as not found.
#
# Usage:
#   tools/callgrind-cost.sh [TARGET_DIR]
# TARGET_DIR is a cargo target directory holding a release build, or its release directory
# itself. Default: $CARGO_TARGET_DIR, else the repository's target/. Build it with
# `cargo build --release --bins` right before (the release profile keeps the line tables that
# give callgrind its names; a `cargo bench` in the same target directory leaves behind a
# controller-daemon built with the dev-dependencies' features, and `cargo build --release
# --bins` puts the plain one back).
# Environment (all optional):
#   EXAMPLE=1           the built-in example config (1, 2 or 3)
#   TICKS1=2000 TICKS2=4000   the two run lengths (TICKS2 > TICKS1)
#   PERIOD_US=1000      the period T in microseconds (lockstep has no clock: T only sets the
#                       simulated time; duration = ticks x T)
#   REPEAT=1            measure everything this many times (one table each, then the spread)
#   STEP_FN='(^|[^A-Za-z0-9_])Controller(<.*>)?( as [^ ]+)?>?::step$'   extended (awk) regex
#                       on callgrind's function names: `a::b::Controller::step`,
#                       `Controller<T>::step`, `<a::Controller as a::Law>::step`
#   READY_CONTROLLER='waiting for a plant'      the controller is ready for its peer
#   READY_PLANT='waiting for a controller'      the plant is ready for its peer
#   RUN_TIMEOUT=1800    seconds before a daemon is given up (SIGTERM; it stops cleanly)
#   KEEP=DIR            keep the callgrind files, logs and daemon outputs in DIR (default: a
#                       temporary directory, removed at the end unless a run failed)
# Needs bash, coreutils, grep, sed, awk and valgrind; nothing else.

set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/.." && pwd)

target=${1:-${CARGO_TARGET_DIR:-$repo/target}}
if [[ -x $target/controller-daemon && -x $target/plant-daemon ]]; then
    bin=$target
else
    bin=$target/release
fi
for b in controller-daemon plant-daemon; do
    [[ -x $bin/$b ]] || { echo "callgrind-cost: no $bin/$b (build with: cargo build --release --bins)" >&2; exit 2; }
done
bin=$(cd "$bin" && pwd)
command -v valgrind >/dev/null || { echo "callgrind-cost: valgrind is not installed" >&2; exit 2; }

EXAMPLE=${EXAMPLE:-1}
TICKS1=${TICKS1:-2000}
TICKS2=${TICKS2:-4000}
PERIOD_US=${PERIOD_US:-1000}
REPEAT=${REPEAT:-1}
STEP_FN=${STEP_FN:-'(^|[^A-Za-z0-9_])Controller(<.*>)?( as [^ ]+)?>?::step$'}
READY_CONTROLLER=${READY_CONTROLLER:-'waiting for a plant'}
READY_PLANT=${READY_PLANT:-'waiting for a controller'}
RUN_TIMEOUT=${RUN_TIMEOUT:-1800}
(( TICKS2 > TICKS1 && TICKS1 > 0 )) || { echo "callgrind-cost: need TICKS2 > TICKS1 > 0" >&2; exit 2; }

if [[ -n ${KEEP:-} ]]; then
    work=$KEEP
    mkdir -p "$work"
else
    work=$(mktemp -d "${TMPDIR:-/tmp}/callgrind-cost.XXXXXX")
fi
work=$(cd "$work" && pwd)

first_pid=
cleanup() {
    # Only our own first daemon, if a failure left it running.
    if [[ -n $first_pid ]] && kill -0 "$first_pid" 2>/dev/null; then
        kill -TERM "$first_pid" 2>/dev/null || true
        wait "$first_pid" 2>/dev/null || true
    fi
    if [[ -z ${KEEP:-} ]]; then rm -rf "$work"; fi
}
trap cleanup EXIT

die() {
    echo "callgrind-cost: $*" >&2
    echo "callgrind-cost: the logs are in $work" >&2
    KEEP=${KEEP:-$work}
    exit 1
}

# The whole process's Ir: the `totals:` line callgrind writes at the end of its file.
total_ir() {
    awk '/^totals:/ { print $2; found = 1 } END { if (!found) exit 1 }' "$1"
}

# "<calls> <inclusive Ir> <names>" of the functions whose name matches $2, summed over their call
# sites (calls made from inside a matching function, i.e. recursion, are left out so that
# nothing counts twice). Names are compressed in the file: `(id) name` the first time, `(id)`
# after; a call record is `cfn=...`, `calls=<n> <pos>`, then `<pos> <inclusive Ir>`.
step_cost() {
    awk -v re="$2" '
        function name(s,   id, rest) {
            if (match(s, /^\([0-9]+\)/)) {
                id = substr(s, 2, RLENGTH - 2)
                rest = substr(s, RLENGTH + 1); sub(/^ /, "", rest)
                if (rest != "") names[id] = rest
                return names[id]
            }
            return s
        }
        /^fn=/  { inside = (name(substr($0, 4)) ~ re); next }
        /^cfn=/ { callee = name(substr($0, 5)); next }
        /^calls=/ {
            n = substr($1, 7) + 0
            if ((getline cost) <= 0) exit 1
            k = split(cost, f, " ")
            if (callee ~ re && !inside) { calls += n; ir += f[k]; matched[callee] = 1 }
            next
        }
        END {
            list = ""
            for (m in matched) list = list (list == "" ? "" : " | ") m
            printf "%d %d %s\n", calls, ir, list
        }
    ' "$1"
}

# json_has FILE KEY VALUE: the summary has "KEY": VALUE.
json_has() {
    grep -Eq "\"$2\": *$3([,}]|\$)" "$1"
}

# run_loop DIR TICKS FIRST: one lockstep run of TICKS ticks in DIR, both daemons under
# callgrind, FIRST (controller or plant) started first and the other once FIRST is ready.
run_loop() {
    local dir=$1 ticks=$2 first=$3
    local second ready
    if [[ $first == controller ]]; then second=plant ready=$READY_CONTROLLER; else second=controller ready=$READY_PLANT; fi
    local tag=${dir##*/}
    rm -rf "$dir"
    mkdir -p "$dir/iox"
    local common=(--example "$EXAMPLE" --lockstep --period "${PERIOD_US}us"
        --duration "$((ticks * PERIOD_US))us" --loop-name "cgcost-$$-$tag")
    local -A extra=([controller]="--plant-timeout 600s" [plant]="")
    export FUZZLOOP_IOX_ROOT=$dir/iox/ FUZZLOOP_IOX_PREFIX="cg$$${tag//[^a-z0-9]/}_"
    daemon() {
        local role=$1
        # shellcheck disable=SC2086
        timeout --signal=TERM "$RUN_TIMEOUT" valgrind --tool=callgrind \
            --callgrind-out-file="$dir/$role.callgrind" --log-file="$dir/$role.valgrind.log" \
            "$bin/$role-daemon" "${common[@]}" --out "$dir/$role" ${extra[$role]} \
            >"$dir/$role.stdout" 2>"$dir/$role.stderr"
    }

    daemon "$first" &
    first_pid=$!
    local waited=0
    until grep -Eq "$ready" "$dir/$first.stderr" 2>/dev/null; do
        kill -0 "$first_pid" 2>/dev/null || die "$tag: $first-daemon ended before it was ready (see $dir/$first.stderr)"
        (( waited < 3000 )) || die "$tag: $first-daemon did not print /$ready/ within 300 s"
        sleep 0.1
        waited=$((waited + 1))
    done
    local src=0 frc=0
    daemon "$second" || src=$?
    wait "$first_pid" || frc=$?
    first_pid=
    # iceoryx2 leaves its 16-byte global management segment behind by design; this run's prefix
    # is its own, so remove it.
    if [[ -d /dev/shm ]]; then rm -f /dev/shm/"$FUZZLOOP_IOX_PREFIX"*; fi
    (( src == 0 )) || die "$tag: $second-daemon exited with $src (see $dir/$second.stderr)"
    (( frc == 0 )) || die "$tag: $first-daemon exited with $frc (see $dir/$first.stderr)"
    for role in plant controller; do
        local j=$dir/$role/$role.json
        [[ -f $j ]] || die "$tag: no $j"
        json_has "$j" mode '"lockstep"' || die "$tag: $j is not a lockstep run"
        json_has "$j" ticks "$ticks" || die "$tag: $j does not have \"ticks\": $ticks"
        [[ -s $dir/$role.callgrind ]] || die "$tag: callgrind wrote no $dir/$role.callgrind"
    done
}

# 1234567 -> 1,234,567 (whatever the locale).
fmt() { sed -e ':a' -e 's/\([0-9]\)\([0-9]\{3\}\)\($\|[,.]\)/\1,\2\3/' -e 'ta' <<<"$1"; }

declare -A marginals=([controller]="" [plant]="")
echo "callgrind-cost: $bin, example $EXAMPLE, lockstep, T = ${PERIOD_US} us, $TICKS1 and $TICKS2 ticks; $(valgrind --version)"
for b in controller-daemon plant-daemon; do
    echo "callgrind-cost: $b: sha256 $(sha256sum "$bin/$b" | cut -c1-16), built $(date -u -r "$bin/$b" +%FT%TZ)"
done
echo "callgrind-cost: scratch directory $work"
for r in $(seq 1 "$REPEAT"); do
    for ticks in "$TICKS1" "$TICKS2"; do
        echo "callgrind-cost: repeat $r, $ticks ticks: controller first (the plant's profile) ..." >&2
        run_loop "$work/r$r-$ticks-c" "$ticks" controller
        echo "callgrind-cost: repeat $r, $ticks ticks: plant first (the controller's profile) ..." >&2
        run_loop "$work/r$r-$ticks-p" "$ticks" plant
    done
    echo
    echo "repeat $r of $REPEAT"
    printf '%-12s %16s %16s %16s %24s\n' daemon "Ir $TICKS1 ticks" "Ir $TICKS2 ticks" "marginal Ir/tick" "Controller::step Ir/call"
    step_line=
    for role in controller plant; do
        # Each daemon's profile from the run where it was started second.
        if [[ $role == controller ]]; then run=p; else run=c; fi
        f1=$work/r$r-$TICKS1-$run/$role.callgrind
        f2=$work/r$r-$TICKS2-$run/$role.callgrind
        a=$(total_ir "$f1") || die "no totals in $f1"
        b=$(total_ir "$f2") || die "no totals in $f2"
        marginal=$(awk -v a="$a" -v b="$b" -v n="$((TICKS2 - TICKS1))" 'BEGIN { printf "%.0f", (b - a) / n }')
        marginals[$role]+="$marginal "
        step=-
        if [[ $role == controller ]]; then
            read -r c1 s1 step_names < <(step_cost "$f1" "$STEP_FN")
            read -r c2 s2 _ < <(step_cost "$f2" "$STEP_FN")
            if (( c1 > 0 && c2 > 0 )); then
                step=$(awk -v s="$s1" -v c="$c1" 'BEGIN { printf "%.1f", s / c }')
                step_line=$(printf 'Controller::step: %s ticks: %s calls, %s Ir inclusive, %.1f Ir/call; %s ticks: %s calls, %s Ir, %.1f Ir/call' \
                    "$TICKS1" "$(fmt "$c1")" "$(fmt "$s1")" "$(awk -v s="$s1" -v c="$c1" 'BEGIN { print s / c }')" \
                    "$TICKS2" "$(fmt "$c2")" "$(fmt "$s2")" "$(awk -v s="$s2" -v c="$c2" 'BEGIN { print s / c }')")
            else
                step="not found"
                step_line="Controller::step: no calls to a function matching /$STEP_FN/ (renamed? inlined into its caller?)"
            fi
        fi
        printf '%-12s %16s %16s %16s %24s\n' "$role" "$(fmt "$a")" "$(fmt "$b")" "$(fmt "$marginal")" "$step"
    done
    echo "$step_line"
    [[ -z ${step_names:-} ]] || echo "Controller::step: the function counted: $step_names"
done

if (( REPEAT > 1 )); then
    echo
    echo "marginal Ir/tick over the $REPEAT repeats: median (min .. max; spread = (max - min) / median)"
    for role in controller plant; do
        # shellcheck disable=SC2086
        printf '%s\n' ${marginals[$role]} | sort -n | awk -v role="$role" '
            { v[NR] = $1 }
            END {
                med = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
                printf "%-12s %8.0f  (%d .. %d; %.2f %%)\n", role, med, v[1], v[NR], 100 * (v[NR] - v[1]) / med
            }'
    done
fi
