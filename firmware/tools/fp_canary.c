/* Deliberately uses floating point: `make cross` checks that
 * check_no_fp.sh rejects this object, so the check cannot pass vacuously. */
float spo_fp_canary(float a, int b) { return a * (float)b + 0.5f; }
