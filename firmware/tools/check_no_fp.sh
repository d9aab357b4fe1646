#!/usr/bin/env bash
# Fail if any given ARM object contains a floating-point instruction or a
# reference to a soft-float helper. Used on the fixed-point cross builds.
#   check_no_fp.sh <objdump> <nm> <object>...
set -euo pipefail
objdump=$1; nm=$2; shift 2
status=0
for obj in "$@"; do
  # VFP/NEON mnemonics all start with 'v' (vadd, vldr, vmov, vcvt, vpush, vmrs, ...)
  fp_insn=$("$objdump" -d --no-show-raw-insn "$obj" | awk -F'\t' 'NF >= 2 && $2 ~ /^v[a-z]/ {print "  " $0}')
  # soft-float ABI helpers (RTABI __aeabi_f*/__aeabi_d*, conversions) and libgcc names
  soft=$("$nm" -u "$obj" | awk '{print $NF}' | grep -E '^(__aeabi_(f|d|[iul]2[fd]|ui2[fd]|ul2[fd])|__(add|sub|mul|div|neg|cmp|eq|ne|lt|le|gt|ge|unord|fix|fixuns|float|floatun|extend|trunc|pow|powi)[a-z]*[sdtx]f[0-9]*$|__(add|sub|mul|div)[sdt]f3$)' || true)
  if [ -n "$fp_insn" ] || [ -n "$soft" ]; then
    echo "check_no_fp: $obj uses floating point:" >&2
    [ -n "$fp_insn" ] && echo "$fp_insn" | head -20 >&2
    [ -n "$soft" ] && echo "$soft" | sed 's/^/  undefined /' >&2
    status=1
  else
    echo "check_no_fp: $(basename "$(dirname "$obj")")/$(basename "$obj"): no FP instruction, no soft-float call"
  fi
done
exit $status
