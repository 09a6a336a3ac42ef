/* SPDX-License-Identifier: MIT */
/*
 * qemu_main.c - bare-metal test image: runs the kernel on the compiled-in vectors of
 * pqlf_vectors.h and reports over semihosting:
 *   "PQLF-QEMU n=<count>"
 *   "ids <id> <id> ..."                  every vector's class id, 32 per line, in order
 *   "raw <k> <out0> <out1> ..."          raw outputs of the first PQLF_N_RAW_VECTORS vectors
 *   "mismatches <m>" and "PASS" or "FAIL" (against the Python reference's expected values)
 * main returns 0 only when nothing mismatched; the start-up code turns that into SYS_EXIT.
 */
#include <stdint.h>

#include "classify_dispatch.h"
#include "pqlf_infer.h"
#include "pqlf_vectors.h"
#include "semihost.h"

static char line[16 * 32 + 64];

int main(void)
{
    uint32_t mismatches = 0;
    uint32_t i;
    char *p = fmt_str(line, "PQLF-QEMU n=");
    p = fmt_i32(p, PQLF_N_VECTORS);
    (void)fmt_str(p, "\n");
    semihost_write0(line);
    p = line;
    for (i = 0; i < PQLF_N_VECTORS; ++i) {
        const uint16_t id = classify(pqlf_vectors[i]);
        if (id != pqlf_expected_ids[i]) {
            ++mismatches;
        }
        if (i % 32u == 0u) {
            p = fmt_str(line, "ids");
        }
        p = fmt_str(p, " ");
        p = fmt_i32(p, (int32_t)id);
        if (i % 32u == 31u || i + 1u == PQLF_N_VECTORS) {
            (void)fmt_str(p, "\n");
            semihost_write0(line);
        }
    }
#if PQLF_N_RAW_VECTORS > 0
    for (i = 0; i < PQLF_N_RAW_VECTORS; ++i) {
        int32_t outputs[PQLF_N_OUTPUTS];
        uint32_t o;
        pqlf_infer(pqlf_vectors[i], outputs);
        p = fmt_str(line, "raw ");
        p = fmt_i32(p, (int32_t)i);
        for (o = 0; o < PQLF_N_OUTPUTS; ++o) {
            p = fmt_str(p, " ");
            p = fmt_i32(p, outputs[o]);
            if (outputs[o] != pqlf_expected_raw[i][o]) {
                ++mismatches;
            }
        }
        (void)fmt_str(p, "\n");
        semihost_write0(line);
    }
#endif
    p = fmt_str(line, "mismatches ");
    p = fmt_i32(p, (int32_t)mismatches);
    (void)fmt_str(p, mismatches == 0u ? "\nPASS\n" : "\nFAIL\n");
    semihost_write0(line);
    return mismatches == 0u ? 0 : 1;
}
