/* SPDX-License-Identifier: MIT */
/*
 * pqlf_step_bench.c - the C step timed in C, no Python (hil/latency, `make bench`): argv[1] steps of
 * pqlf_step over the recorded ticks of pqlf_cost_frames.h (restarting from a fresh pqlf_state at the
 * end of the recording, untimed), each timed with clock_gettime(CLOCK_MONOTONIC). Writes the spans in
 * ns as int64 to the file argv[2] and prints "steps <n> stops <s> frames <f>" (STOP decisions and
 * frames written: what the Python side checks the run by). The configuration is the host's
 * pqlf_config as bytes (pqlf_bench_config in the header: same compiler, same layout).
 */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "pqlf_controller.h"
#include "pqlf_cost_frames.h"

static int64_t now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + (int64_t)t.tv_nsec;
}

int main(int argc, char **argv)
{
    static pqlf_state state;
    pqlf_config config;
    pqlf_can_frame out[2];
    pqlf_decision decision;
    const long steps = argc > 2 ? strtol(argv[1], NULL, 10) : 0;
    int64_t *spans = steps > 0 ? malloc((size_t)steps * sizeof *spans) : NULL;
    FILE *file = argc > 2 ? fopen(argv[2], "wb") : NULL;
    unsigned long stops = 0, frames = 0;
    uint32_t k = PQLF_COST_TICKS;
    long i;
    if (spans == NULL || file == NULL || sizeof config != sizeof pqlf_bench_config) {
        fprintf(stderr, "usage: pqlf_step_bench STEPS SPANS.bin (config of %u bytes, header has %u)\n",
                (unsigned)sizeof config, (unsigned)sizeof pqlf_bench_config);
        return 2;
    }
    memcpy(&config, pqlf_bench_config, sizeof config);
    for (i = 0; i < steps; ++i) {
        uint32_t first, n;
        int64_t t0, t1;
        if (k == PQLF_COST_TICKS) {
            pqlf_init(&state, &config);
            k = 0;
        }
        first = pqlf_cost_start[k];
        n = pqlf_cost_start[k + 1u] - first;
        t0 = now_ns();
        frames += pqlf_step(&state, &pqlf_cost_frames[first], n, (int64_t)k, out, &decision);
        t1 = now_ns();
        spans[i] = t1 - t0;
        stops += decision.mode == PQLF_MODE_STOP;
        ++k;
    }
    if (fwrite(spans, sizeof *spans, (size_t)steps, file) != (size_t)steps || fclose(file) != 0) {
        fprintf(stderr, "cannot write %s\n", argv[2]);
        return 1;
    }
    printf("steps %ld stops %lu frames %lu\n", steps, stops, frames);
    free(spans);
    return 0;
}
