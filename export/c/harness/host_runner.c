/* SPDX-License-Identifier: MIT */
/*
 * host_runner.c - host test-vector runner for the pqlf kernel.
 *
 * Reads one vector per line on stdin: PQLF_N_INPUTS integers separated by blanks (for the
 * perceptron: "left front right" in whole cm, 0..65535; for the Q-network also the goal's bearing
 * in mrad and distance in cm) and prints one class id per line.
 * With --raw, each line is "id out0 out1 ...", the raw output-layer integers.
 * With --domain LOW0 HIGH0 LOW1 HIGH1 ..., it reads nothing and prints the id of every integer
 * vector of that box, one per line, in lexicographic order (the first input slowest): the
 * exhaustive check of the finite input domain (export/domain_check.py), without piping 10^6 lines in.
 * Exit status: 0 on success, 2 on a malformed line or argument (reported on stderr).
 */
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "classify_dispatch.h"
#include "pqlf_infer.h"

static int parse_line(const char *line, int32_t *values)
{
    const char *cursor = line;
    int i;
    for (i = 0; i < PQLF_N_INPUTS; ++i) {
        char *end = NULL;
        long value;
        errno = 0;
        value = strtol(cursor, &end, 10);
        if (end == cursor || errno != 0 || value < INT32_MIN || value > INT32_MAX) {
            return 0;
        }
        values[i] = (int32_t)value;
        cursor = end;
    }
    while (*cursor == ' ' || *cursor == '\t' || *cursor == '\r' || *cursor == '\n') {
        ++cursor;
    }
    return *cursor == '\0';
}

/* One whole argument as an int32 (nothing before or after the digits). */
static int parse_int(const char *text, int32_t *value)
{
    char *end = NULL;
    long parsed;
    errno = 0;
    parsed = strtol(text, &end, 10);
    if (end == text || *end != '\0' || errno != 0 || parsed < INT32_MIN || parsed > INT32_MAX) {
        return 0;
    }
    *value = (int32_t)parsed;
    return 1;
}

/* Every vector of [low[i], high[i]] per input, as nested loops with input 0 outermost. */
static int run_domain(char **bounds)
{
    int32_t low[PQLF_N_INPUTS];
    int32_t high[PQLF_N_INPUTS];
    int32_t values[PQLF_N_INPUTS];
    int i;
    for (i = 0; i < PQLF_N_INPUTS; ++i) {
        if (!parse_int(bounds[2 * i], &low[i]) || !parse_int(bounds[2 * i + 1], &high[i]) || low[i] > high[i]) {
            fprintf(stderr, "--domain: input %d needs integers LOW <= HIGH\n", i);
            return 2;
        }
        values[i] = low[i];
    }
    for (;;) {
        printf("%u\n", (unsigned)classify(values));
        for (i = PQLF_N_INPUTS - 1; i >= 0 && values[i] == high[i]; --i) {
            values[i] = low[i];
        }
        if (i < 0) {
            return 0;
        }
        ++values[i];
    }
}

int main(int argc, char **argv)
{
    char line[512];
    int raw = 0;
    unsigned long line_no = 0;
    if (argc == 2 && strcmp(argv[1], "--raw") == 0) {
        raw = 1;
    } else if (argc == 2 + 2 * PQLF_N_INPUTS && strcmp(argv[1], "--domain") == 0) {
        return run_domain(argv + 2);
    } else if (argc != 1) {
        fprintf(stderr,
                "usage: %s [--raw] < vectors (one line of %d integers per vector)\n"
                "       %s --domain LOW0 HIGH0 ... (%d pairs): the id of every vector of that box\n",
                argv[0], PQLF_N_INPUTS, argv[0], PQLF_N_INPUTS);
        return 2;
    }
    while (fgets(line, sizeof line, stdin) != NULL) {
        int32_t values[PQLF_N_INPUTS];
        ++line_no;
        if (!parse_line(line, values)) {
            fprintf(stderr, "line %lu: expected %d integers\n", line_no, PQLF_N_INPUTS);
            return 2;
        }
        if (raw) {
            int32_t outputs[PQLF_N_OUTPUTS];
            int o;
            pqlf_infer(values, outputs);
            if (pqlf_argmax(outputs, PQLF_N_OUTPUTS) != classify(values)) {
                fprintf(stderr, "line %lu: pqlf_predict and pqlf_infer disagree\n", line_no);
                return 3;
            }
            printf("%u", (unsigned)pqlf_argmax(outputs, PQLF_N_OUTPUTS));
            for (o = 0; o < PQLF_N_OUTPUTS; ++o) {
                printf(" %" PRId32, outputs[o]);
            }
            printf("\n");
        } else {
            printf("%u\n", (unsigned)classify(values));
        }
    }
    return 0;
}
