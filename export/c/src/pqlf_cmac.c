/* SPDX-License-Identifier: MIT */
/*
 * pqlf_cmac.c - AES-128 (FIPS-197) and AES-CMAC (NIST SP 800-38B, RFC 4493); API in pqlf_cmac.h.
 *
 * Compact: one 256-byte S-box and no other table (no 4 KiB T-tables; round constants by xtime). The
 * state is four 32-bit column words built from bytes by shifts (no alignment or byte-order assumption,
 * fine for the Cortex-M0), so SubBytes and ShiftRows are one pass of 16 S-box lookups and MixColumns is
 * xtime on the four bytes of a column at once: about 1,750 instructions per block on a Cortex-M4, half
 * of a byte-at-a-time loop's, for the same flash. No branch depends on the key or the data; the S-box
 * lookups are the only secret-dependent memory indices (see pqlf_cmac.h on timing).
 */
#include "pqlf_cmac.h"

static const uint8_t sbox[256] = {
    0x63u, 0x7cu, 0x77u, 0x7bu, 0xf2u, 0x6bu, 0x6fu, 0xc5u, 0x30u, 0x01u, 0x67u, 0x2bu, 0xfeu, 0xd7u, 0xabu, 0x76u,
    0xcau, 0x82u, 0xc9u, 0x7du, 0xfau, 0x59u, 0x47u, 0xf0u, 0xadu, 0xd4u, 0xa2u, 0xafu, 0x9cu, 0xa4u, 0x72u, 0xc0u,
    0xb7u, 0xfdu, 0x93u, 0x26u, 0x36u, 0x3fu, 0xf7u, 0xccu, 0x34u, 0xa5u, 0xe5u, 0xf1u, 0x71u, 0xd8u, 0x31u, 0x15u,
    0x04u, 0xc7u, 0x23u, 0xc3u, 0x18u, 0x96u, 0x05u, 0x9au, 0x07u, 0x12u, 0x80u, 0xe2u, 0xebu, 0x27u, 0xb2u, 0x75u,
    0x09u, 0x83u, 0x2cu, 0x1au, 0x1bu, 0x6eu, 0x5au, 0xa0u, 0x52u, 0x3bu, 0xd6u, 0xb3u, 0x29u, 0xe3u, 0x2fu, 0x84u,
    0x53u, 0xd1u, 0x00u, 0xedu, 0x20u, 0xfcu, 0xb1u, 0x5bu, 0x6au, 0xcbu, 0xbeu, 0x39u, 0x4au, 0x4cu, 0x58u, 0xcfu,
    0xd0u, 0xefu, 0xaau, 0xfbu, 0x43u, 0x4du, 0x33u, 0x85u, 0x45u, 0xf9u, 0x02u, 0x7fu, 0x50u, 0x3cu, 0x9fu, 0xa8u,
    0x51u, 0xa3u, 0x40u, 0x8fu, 0x92u, 0x9du, 0x38u, 0xf5u, 0xbcu, 0xb6u, 0xdau, 0x21u, 0x10u, 0xffu, 0xf3u, 0xd2u,
    0xcdu, 0x0cu, 0x13u, 0xecu, 0x5fu, 0x97u, 0x44u, 0x17u, 0xc4u, 0xa7u, 0x7eu, 0x3du, 0x64u, 0x5du, 0x19u, 0x73u,
    0x60u, 0x81u, 0x4fu, 0xdcu, 0x22u, 0x2au, 0x90u, 0x88u, 0x46u, 0xeeu, 0xb8u, 0x14u, 0xdeu, 0x5eu, 0x0bu, 0xdbu,
    0xe0u, 0x32u, 0x3au, 0x0au, 0x49u, 0x06u, 0x24u, 0x5cu, 0xc2u, 0xd3u, 0xacu, 0x62u, 0x91u, 0x95u, 0xe4u, 0x79u,
    0xe7u, 0xc8u, 0x37u, 0x6du, 0x8du, 0xd5u, 0x4eu, 0xa9u, 0x6cu, 0x56u, 0xf4u, 0xeau, 0x65u, 0x7au, 0xaeu, 0x08u,
    0xbau, 0x78u, 0x25u, 0x2eu, 0x1cu, 0xa6u, 0xb4u, 0xc6u, 0xe8u, 0xddu, 0x74u, 0x1fu, 0x4bu, 0xbdu, 0x8bu, 0x8au,
    0x70u, 0x3eu, 0xb5u, 0x66u, 0x48u, 0x03u, 0xf6u, 0x0eu, 0x61u, 0x35u, 0x57u, 0xb9u, 0x86u, 0xc1u, 0x1du, 0x9eu,
    0xe1u, 0xf8u, 0x98u, 0x11u, 0x69u, 0xd9u, 0x8eu, 0x94u, 0x9bu, 0x1eu, 0x87u, 0xe9u, 0xceu, 0x55u, 0x28u, 0xdfu,
    0x8cu, 0xa1u, 0x89u, 0x0du, 0xbfu, 0xe6u, 0x42u, 0x68u, 0x41u, 0x99u, 0x2du, 0x0fu, 0xb0u, 0x54u, 0xbbu, 0x16u,
};

/* Multiplication by x in GF(2^8) modulo x^8 + x^4 + x^3 + x + 1 of each of the four bytes of a word,
 * without a branch. */
static uint32_t xtime4(uint32_t w) { return ((w & 0x7F7F7F7Fu) << 1) ^ (((w >> 7) & 0x01010101u) * 0x1Bu); }

static uint32_t rotr8(uint32_t w) { return (w >> 8) | (w << 24); }

static uint32_t sub_word(uint32_t w)
{
    return (uint32_t)sbox[w & 0xFFu] | ((uint32_t)sbox[(w >> 8) & 0xFFu] << 8) |
           ((uint32_t)sbox[(w >> 16) & 0xFFu] << 16) | ((uint32_t)sbox[w >> 24] << 24);
}

/* Bytes 4j .. 4j+3 as a word, byte 4j lowest: one column of the state, row r in bits 8r .. 8r+7. */
static uint32_t load_column(const uint8_t *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

static void store_column(uint8_t *b, uint32_t w)
{
    b[0] = (uint8_t)w;
    b[1] = (uint8_t)(w >> 8);
    b[2] = (uint8_t)(w >> 16);
    b[3] = (uint8_t)(w >> 24);
}

void pqlf_aes128_key_schedule(pqlf_aes128 *aes, const uint8_t key[PQLF_AES128_KEY_BYTES])
{
    uint32_t *w = aes->round_keys;
    uint32_t rcon = 1u, i;
    for (i = 0u; i < 4u; ++i) {
        w[i] = load_column(&key[4u * i]);
    }
    for (i = 4u; i < PQLF_AES128_SCHEDULE_WORDS; ++i) {
        uint32_t temp = w[i - 1u];
        if (i % 4u == 0u) { /* RotWord, SubWord, Rcon: by the position, never by the key */
            temp = sub_word(rotr8(temp)) ^ rcon;
            rcon = xtime4(rcon);
        }
        w[i] = w[i - 4u] ^ temp;
    }
}

/* SubBytes and ShiftRows from columns c into columns s: ShiftRows moves row r by r columns to the left, so
 * the new column j takes row r from column j + r. */
static void sub_shift(const uint32_t c[4], uint32_t s[4])
{
    uint32_t j;
    for (j = 0u; j < 4u; ++j) {
        s[j] = (uint32_t)sbox[c[j] & 0xFFu] | ((uint32_t)sbox[(c[(j + 1u) & 3u] >> 8) & 0xFFu] << 8) |
               ((uint32_t)sbox[(c[(j + 2u) & 3u] >> 16) & 0xFFu] << 16) |
               ((uint32_t)sbox[c[(j + 3u) & 3u] >> 24] << 24);
    }
}

void pqlf_aes128_encrypt_block(const pqlf_aes128 *aes, const uint8_t in[PQLF_AES_BLOCK_BYTES],
                               uint8_t out[PQLF_AES_BLOCK_BYTES])
{
    /* The state is four column words: row r of column j in bits 8r .. 8r+7 of c[j]. */
    const uint32_t *round_key = aes->round_keys;
    uint32_t c[4], s[4], round, j;
    for (j = 0u; j < 4u; ++j) {
        c[j] = load_column(&in[4u * j]) ^ round_key[j];
    }
    for (round = 1u; round < PQLF_AES128_ROUNDS; ++round) {
        round_key += 4;
        sub_shift(c, s);
        for (j = 0u; j < 4u; ++j) { /* MixColumns (2a_r + 3a_(r+1) + a_(r+2) + a_(r+3) in row r), AddRoundKey */
            const uint32_t w = s[j], pairs = w ^ rotr8(w);    /* a_r + a_(r+1) */
            const uint32_t all = pairs ^ rotr8(rotr8(pairs)); /* a_0 + a_1 + a_2 + a_3 */
            c[j] = w ^ all ^ xtime4(pairs) ^ round_key[j];
        }
    }
    round_key += 4;
    sub_shift(c, s); /* the last round has no MixColumns */
    for (j = 0u; j < 4u; ++j) {
        store_column(&out[4u * j], s[j] ^ round_key[j]);
    }
}

/* SP 800-38B's subkey step: out = in << 1, then XOR 0x87 into the last byte when in's top bit was set. */
static void dbl(const uint8_t in[PQLF_AES_BLOCK_BYTES], uint8_t out[PQLF_AES_BLOCK_BYTES])
{
    const uint32_t carry = (uint32_t)in[0] >> 7;
    uint32_t i;
    for (i = 0u; i + 1u < PQLF_AES_BLOCK_BYTES; ++i) {
        out[i] = (uint8_t)(((uint32_t)in[i] << 1) | ((uint32_t)in[i + 1u] >> 7));
    }
    out[PQLF_AES_BLOCK_BYTES - 1u] = (uint8_t)(((uint32_t)in[PQLF_AES_BLOCK_BYTES - 1u] << 1) ^ (0x87u & (0u - carry)));
}

static void wipe(void *memory, uint32_t length)
{
    volatile uint8_t *p = (volatile uint8_t *)memory;
    uint32_t i;
    for (i = 0u; i < length; ++i) {
        p[i] = 0u;
    }
}

void pqlf_cmac_init(pqlf_cmac_ctx *ctx, const uint8_t key[PQLF_AES128_KEY_BYTES])
{
    uint8_t l[PQLF_AES_BLOCK_BYTES];
    uint32_t i;
    for (i = 0u; i < PQLF_AES_BLOCK_BYTES; ++i) { /* a loop, not an initialiser: no memset call on the M0 */
        l[i] = 0u;
    }
    pqlf_aes128_key_schedule(&ctx->aes, key);
    pqlf_aes128_encrypt_block(&ctx->aes, l, l);
    dbl(l, ctx->k1);
    dbl(ctx->k1, ctx->k2);
    wipe(l, sizeof l);
}

void pqlf_cmac(const pqlf_cmac_ctx *ctx, const uint8_t *message, uint32_t length, uint8_t tag[PQLF_CMAC_TAG_BYTES])
{
    uint8_t x[PQLF_AES_BLOCK_BYTES];
    uint32_t i;
    for (i = 0u; i < PQLF_AES_BLOCK_BYTES; ++i) {
        x[i] = 0u;
    }
    while (length > PQLF_AES_BLOCK_BYTES) { /* every block but the last: X = AES(X ^ M_i) */
        for (i = 0u; i < PQLF_AES_BLOCK_BYTES; ++i) {
            x[i] = (uint8_t)(x[i] ^ message[i]);
        }
        pqlf_aes128_encrypt_block(&ctx->aes, x, x);
        message += PQLF_AES_BLOCK_BYTES;
        length -= PQLF_AES_BLOCK_BYTES;
    }
    if (length == PQLF_AES_BLOCK_BYTES) { /* a complete last block: XOR K1 */
        for (i = 0u; i < PQLF_AES_BLOCK_BYTES; ++i) {
            x[i] = (uint8_t)(x[i] ^ message[i] ^ ctx->k1[i]);
        }
    } else { /* a padded last block (the empty message included): M_n || 10..0, XOR K2 */
        for (i = 0u; i < length; ++i) {
            x[i] = (uint8_t)(x[i] ^ message[i]);
        }
        x[length] = (uint8_t)(x[length] ^ 0x80u);
        for (i = 0u; i < PQLF_AES_BLOCK_BYTES; ++i) {
            x[i] = (uint8_t)(x[i] ^ ctx->k2[i]);
        }
    }
    pqlf_aes128_encrypt_block(&ctx->aes, x, tag);
}

bool pqlf_tag_equal(const uint8_t *a, const uint8_t *b, uint32_t length)
{
    uint32_t diff = 0u, i;
    for (i = 0u; i < length; ++i) {
        diff |= (uint32_t)(a[i] ^ b[i]);
    }
    return diff == 0u;
}

bool pqlf_cmac_verify(const pqlf_cmac_ctx *ctx, const uint8_t *message, uint32_t length, const uint8_t *tag,
                      uint32_t tag_length)
{
    uint8_t expected[PQLF_CMAC_TAG_BYTES];
    bool equal;
    if (tag_length == 0u || tag_length > PQLF_CMAC_TAG_BYTES) {
        return false;
    }
    pqlf_cmac(ctx, message, length, expected);
    equal = pqlf_tag_equal(expected, tag, tag_length);
    wipe(expected, sizeof expected); /* the tag a forger would need */
    return equal;
}

void pqlf_cmac_clear(pqlf_cmac_ctx *ctx) { wipe(ctx, sizeof *ctx); }
