/* SPDX-License-Identifier: MIT */
/*
 * pqlf_cmac_check.c - pqlf_cmac.c against the vectors of pqlf_cmac_vectors.h (written by
 * export/cmac_build.py: FIPS-197 C.1, RFC 4493's four examples, seeded random keys and messages with
 * the tags of the Python model), on the host (stdout) or bare metal on QEMU (semihosting). Reports:
 *   "PQLF-CMAC aes=<n> cmac=<n>"
 *   "aes <k> <ciphertext hex>"            each AES vector's block as computed
 *   "subkeys <k> <K1 hex> <K2 hex>"       each AES vector key's CMAC subkeys
 *   "cmac <k> <length> <tag hex>"         each CMAC vector's full tag as computed
 *   "mismatches <m>" and "PASS" or "FAIL": against the expected ciphertexts and tags, and
 *                                         pqlf_cmac_verify() on the full, truncated (8 and 4 bytes),
 *                                         bit-flipped and out-of-range tags
 * main returns 0 only when nothing mismatched.
 */
#include <stdbool.h>
#include <stdint.h>

#include "pqlf_cmac.h"
#include "pqlf_cmac_vectors.h"

#ifdef __arm__
#include "semihost.h"
static void emit(const char *text) { semihost_write0(text); }
#else
#include <stdio.h>
static void emit(const char *text) { (void)fputs(text, stdout); }
#endif

static char line[64 + 4 * PQLF_AES_BLOCK_BYTES];

static char *put_text(char *out, const char *text)
{
    while (*text != '\0') {
        *out++ = *text++;
    }
    *out = '\0';
    return out;
}

static char *put_u32(char *out, uint32_t value)
{
    char digits[10];
    int n = 0;
    do {
        digits[n++] = (char)('0' + (int)(value % 10u));
        value /= 10u;
    } while (value != 0u);
    while (n > 0) {
        *out++ = digits[--n];
    }
    *out = '\0';
    return out;
}

static char *put_hex(char *out, const uint8_t *bytes, uint32_t n)
{
    static const char hex[] = "0123456789abcdef";
    uint32_t i;
    *out++ = ' ';
    for (i = 0u; i < n; ++i) {
        *out++ = hex[bytes[i] >> 4];
        *out++ = hex[bytes[i] & 15u];
    }
    *out = '\0';
    return out;
}

static uint32_t check_aes(uint32_t k)
{
    const uint8_t *key = pqlf_aes_vectors[k][0], *expected = pqlf_aes_vectors[k][2];
    pqlf_aes128 aes;
    pqlf_cmac_ctx ctx;
    uint8_t block[PQLF_AES_BLOCK_BYTES];
    char *p;
    pqlf_aes128_key_schedule(&aes, key);
    pqlf_aes128_encrypt_block(&aes, pqlf_aes_vectors[k][1], block);
    p = put_hex(put_u32(put_text(line, "aes "), k), block, PQLF_AES_BLOCK_BYTES);
    (void)put_text(p, "\n");
    emit(line);
    pqlf_cmac_init(&ctx, key);
    p = put_hex(put_u32(put_text(line, "subkeys "), k), ctx.k1, PQLF_AES_BLOCK_BYTES);
    p = put_hex(p, ctx.k2, PQLF_AES_BLOCK_BYTES);
    (void)put_text(p, "\n");
    emit(line);
    pqlf_cmac_clear(&ctx);
    return pqlf_tag_equal(block, expected, PQLF_AES_BLOCK_BYTES) ? 0u : 1u;
}

static uint32_t check_cmac(uint32_t k)
{
    const uint8_t *message = &pqlf_cmac_messages[pqlf_cmac_start[k]];
    const uint32_t length = pqlf_cmac_start[k + 1u] - pqlf_cmac_start[k];
    const uint8_t *expected = pqlf_cmac_tags[k];
    pqlf_cmac_ctx ctx;
    uint8_t tag[PQLF_CMAC_TAG_BYTES], flipped[PQLF_CMAC_TAG_BYTES];
    uint32_t wrong = 0u, i;
    char *p;
    pqlf_cmac_init(&ctx, pqlf_cmac_keys[k]);
    pqlf_cmac(&ctx, message, length, tag);
    p = put_hex(put_u32(put_text(put_u32(put_text(line, "cmac "), k), " "), length), tag, PQLF_CMAC_TAG_BYTES);
    (void)put_text(p, "\n");
    emit(line);
    wrong += pqlf_tag_equal(tag, expected, PQLF_CMAC_TAG_BYTES) ? 0u : 1u;
    wrong += pqlf_cmac_verify(&ctx, message, length, expected, PQLF_CMAC_TAG_BYTES) ? 0u : 1u;
    wrong += pqlf_cmac_verify(&ctx, message, length, expected, 8u) ? 0u : 1u;
    wrong += pqlf_cmac_verify(&ctx, message, length, expected, 4u) ? 0u : 1u;
    for (i = 0u; i < PQLF_CMAC_TAG_BYTES; ++i) {
        flipped[i] = expected[i];
    }
    flipped[(k / 8u) % 4u] ^= (uint8_t)(1u << (k % 8u)); /* one bit of the first four bytes */
    wrong += pqlf_cmac_verify(&ctx, message, length, flipped, 4u) ? 1u : 0u;
    wrong += pqlf_cmac_verify(&ctx, message, length, flipped, PQLF_CMAC_TAG_BYTES) ? 1u : 0u;
    wrong += pqlf_cmac_verify(&ctx, message, length, expected, 0u) ? 1u : 0u;
    wrong += pqlf_cmac_verify(&ctx, message, length, expected, PQLF_CMAC_TAG_BYTES + 1u) ? 1u : 0u;
    pqlf_cmac_clear(&ctx);
    for (i = 0u; i < sizeof ctx; ++i) {
        wrong += ((const uint8_t *)&ctx)[i] != 0u ? 1u : 0u;
    }
    return wrong;
}

int main(void)
{
    uint32_t mismatches = 0u, k;
    char *p = put_u32(put_text(line, "PQLF-CMAC aes="), PQLF_N_AES_VECTORS);
    p = put_u32(put_text(p, " cmac="), PQLF_N_CMAC_VECTORS);
    (void)put_text(p, "\n");
    emit(line);
    for (k = 0u; k < PQLF_N_AES_VECTORS; ++k) {
        mismatches += check_aes(k);
    }
    for (k = 0u; k < PQLF_N_CMAC_VECTORS; ++k) {
        mismatches += check_cmac(k);
    }
    p = put_u32(put_text(line, "mismatches "), mismatches);
    (void)put_text(p, mismatches == 0u ? "\nPASS\n" : "\nFAIL\n");
    emit(line);
    return mismatches == 0u ? 0 : 1;
}
