/* SPDX-License-Identifier: MIT */
/**
 * @file pqlf_cmac.h
 * @brief AES-128 (FIPS-197) and AES-CMAC (NIST SP 800-38B, RFC 4493) in C99: integer only, no heap, no globals.
 *
 * The message authentication code the secured links are built on (the AUTOSAR SecOC way: a CMAC over
 * data id, payload and freshness value, sent truncated to its leftmost bytes). The Python model of the
 * same function is controller/security.py; tests/firmware holds the two equal byte for byte and both
 * to the standards' test vectors (FIPS-197 Appendix C.1, RFC 4493 section 4), on the host and on
 * QEMU's Cortex-M4.
 *
 * Use: one pqlf_cmac_ctx per key, set up once with pqlf_cmac_init() (the key schedule and the two
 * subkeys K1, K2: nothing is expanded again per message), then pqlf_cmac() or pqlf_cmac_verify() per
 * message; pqlf_cmac_clear() when the key is retired. The key is set at run time (read from the
 * device's key store); never compile it into a header.
 *
 * Memory: every byte of key material is in the caller's context; the only table is the 256-byte
 * S-box (const, in flash); the functions use a bounded stack of their own and are reentrant.
 *
 * Timing: the code has no branch and no memory index that depends on the key or the data except the
 * S-box lookups. On a Cortex-M0/M4 without a data cache (flash and SRAM at fixed wait states) those
 * take the same time for every index; on a CPU with a cache (the host) they can leak key bits to a
 * cache-timing attacker. docs/SECURITY.md says what this does and does not protect.
 */
#ifndef PQLF_CMAC_H
#define PQLF_CMAC_H

#include <stdbool.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PQLF_AES_BLOCK_BYTES 16u                                    /**< one AES block */
#define PQLF_AES128_KEY_BYTES 16u                                   /**< an AES-128 key */
#define PQLF_AES128_ROUNDS 10u                                      /**< AES-128's rounds */
#define PQLF_AES128_SCHEDULE_WORDS (4u * (PQLF_AES128_ROUNDS + 1u)) /**< the 11 round keys in 32-bit words */
#define PQLF_CMAC_TAG_BYTES 16u                                     /**< a full (untruncated) CMAC tag */

/**
 * An expanded AES-128 key: the 44 words of FIPS-197's key expansion (round key r is words 4r .. 4r+3).
 * Word i holds key-schedule bytes 4i .. 4i+3 with byte 4i in its lowest bits, on any byte order.
 */
typedef struct {
    uint32_t round_keys[PQLF_AES128_SCHEDULE_WORDS]; /**< the round keys, one column per word */
} pqlf_aes128;

/**
 * One CMAC key ready to use: the expanded AES key and the subkeys K1, K2 of SP 800-38B. Caller-owned
 * (static, or on a stack that outlives its use); set up by pqlf_cmac_init(), read only afterwards.
 * It holds the key: keep it out of logs and dumps, and wipe it with pqlf_cmac_clear().
 */
typedef struct {
    pqlf_aes128 aes;                  /**< the expanded key */
    uint8_t k1[PQLF_AES_BLOCK_BYTES]; /**< subkey for a last block that is complete */
    uint8_t k2[PQLF_AES_BLOCK_BYTES]; /**< subkey for a last block that is padded */
} pqlf_cmac_ctx;

/**
 * @brief FIPS-197 key expansion of a 128-bit key.
 * @param aes written: the 11 round keys.
 * @param key the 16 key bytes, read only (may be wiped by the caller afterwards).
 */
void pqlf_aes128_key_schedule(pqlf_aes128 *aes, const uint8_t key[PQLF_AES128_KEY_BYTES]);

/**
 * @brief One AES-128 block encryption (the forward cipher; CMAC needs no decryption).
 * @param aes an expanded key from pqlf_aes128_key_schedule(), read only.
 * @param in the 16-byte plaintext block, read only.
 * @param out written: the 16-byte ciphertext block; may be the same array as @p in.
 */
void pqlf_aes128_encrypt_block(const pqlf_aes128 *aes, const uint8_t in[PQLF_AES_BLOCK_BYTES],
                               uint8_t out[PQLF_AES_BLOCK_BYTES]);

/**
 * @brief Sets up a CMAC context for a key: the key schedule and the subkeys K1 = dbl(L), K2 = dbl(K1)
 *        of L = AES(key, 0^128). Costs about two block encryptions; do it once per key, not per message.
 * @param ctx written: the context.
 * @param key the 16 key bytes, read only.
 */
void pqlf_cmac_init(pqlf_cmac_ctx *ctx, const uint8_t key[PQLF_AES128_KEY_BYTES]);

/**
 * @brief The full 16-byte AES-CMAC tag of a message (RFC 4493's AES-CMAC).
 *
 * SecOC sends the tag truncated: its first bytes (the most significant bits) are the truncated MAC.
 * @param ctx a context from pqlf_cmac_init(), read only.
 * @param message @p length bytes, read only; may be NULL when @p length is 0.
 * @param length the message's length in bytes, any (0 included).
 * @param tag written: the 16-byte tag.
 */
void pqlf_cmac(const pqlf_cmac_ctx *ctx, const uint8_t *message, uint32_t length, uint8_t tag[PQLF_CMAC_TAG_BYTES]);

/**
 * @brief Whether a received, possibly truncated tag is the message's: the CMAC's first @p tag_length
 *        bytes compared with pqlf_tag_equal() (in time independent of where they differ).
 *
 * A truncated tag of n bytes is guessed at random with probability 2^(-8n) per try: the protocol
 * chooses n and must bound the tries (SecOC: a fresh freshness value per try).
 * @param ctx a context from pqlf_cmac_init(), read only.
 * @param message @p length bytes, read only; may be NULL when @p length is 0.
 * @param length the message's length in bytes.
 * @param tag the received tag, @p tag_length bytes, read only.
 * @param tag_length 1..16; any other length is refused (false).
 * @return true only when the tag matches.
 */
bool pqlf_cmac_verify(const pqlf_cmac_ctx *ctx, const uint8_t *message, uint32_t length, const uint8_t *tag,
                      uint32_t tag_length);

/**
 * @brief Whether two byte strings are equal, in a time that depends on @p length only (never on the
 *        bytes, nor on where the first difference is).
 * @param a @p length bytes, read only.
 * @param b @p length bytes, read only.
 * @param length how many bytes to compare; 0 compares nothing and gives true.
 * @return true when all @p length bytes are equal.
 */
bool pqlf_tag_equal(const uint8_t *a, const uint8_t *b, uint32_t length);

/**
 * @brief Wipes a context (every byte zero, through a volatile pointer the compiler keeps): call it
 *        when the key is retired or replaced. The context must be set up again before use.
 * @param ctx the context to wipe.
 */
void pqlf_cmac_clear(pqlf_cmac_ctx *ctx);

#ifdef __cplusplus
}
#endif

#endif
