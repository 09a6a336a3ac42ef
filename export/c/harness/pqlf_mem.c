/* SPDX-License-Identifier: MIT */
/*
 * pqlf_mem.c - the two C library functions the controller step and its struct copies need, for the
 * bare-metal images that link no C library (the PIL image, the size and cost images).
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

void *memcpy(void *dst, const void *src, size_t n)
{
    uint8_t *d = dst;
    const uint8_t *s = src;
    while (n--) {
        *d++ = *s++;
    }
    return dst;
}

void *memset(void *dst, int value, size_t n)
{
    uint8_t *d = dst;
    while (n--) {
        *d++ = (uint8_t)value;
    }
    return dst;
}
