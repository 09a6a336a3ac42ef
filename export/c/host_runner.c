/*
 * host_runner.c - host test-vector runner for the pqlf kernel.
 *
 * Reads one vector per line on stdin: PQLF_N_INPUTS integers separated by blanks (for the
 * perceptron: "left front right" in whole cm, 0..65535; for the Q-network also the goal's bearing
 * in mrad and distance in cm) and prints one class id per line.
 * With --raw, each line is "id out0 out1 ...", the raw output-layer integers.
 * Exit status: 0 on success, 2 on a malformed line (reported on stderr).
 */
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pqlf_infer.h"
#include "classify_dispatch.h"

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


int main(int argc, char **argv)
{
    char line[512];
    int raw = 0;
    unsigned long line_no = 0;
    if (argc == 2 && strcmp(argv[1], "--raw") == 0) {
        raw = 1;
    } else if (argc != 1) {
        fprintf(stderr, "usage: %s [--raw] < vectors (one line of %d integers per vector)\n", argv[0],
                PQLF_N_INPUTS);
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
