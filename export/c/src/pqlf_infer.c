/* SPDX-License-Identifier: MIT */
/*
 * pqlf_infer.c — the integer kernel (C99, no heap, no float, no C library).
 * See pqlf_infer.h for the API and pqlf_model.h for the number formats.
 */
#define PQLF_MODEL_IMPLEMENTATION
#include "pqlf_infer.h"

static int32_t clamp_input(int32_t value, int32_t low, int32_t high)
{
    if (value < low) {
        return low;
    }
    return value > high ? high : value;
}

/* floor(value / 2^shift) without relying on the implementation-defined >> of negative values. */
static int64_t floor_shift(int64_t value, uint8_t shift)
{
    if (value >= 0) {
        return value >> shift;
    }
    return -(((-value) + (((int64_t)1 << shift) - 1)) >> shift);
}

/* Round half up (ties toward +infinity), then ReLU and saturation to 0..PQLF_ACT_MAX. */
static int16_t requantize(int32_t acc, int32_t multiplier, uint8_t shift)
{
    const int64_t product = (int64_t)acc * multiplier + ((int64_t)1 << (shift - 1));
    const int64_t value = floor_shift(product, shift);
    if (value < 0) {
        return 0;
    }
    return (int16_t)(value > PQLF_ACT_MAX ? PQLF_ACT_MAX : value);
}

/* One output of the first layer: int16 weights times the clamped int32 inputs. */
static int32_t dot_inputs(const int16_t *weight, int32_t bias, const int32_t *x, uint16_t n)
{
    int32_t acc = bias;
    uint16_t i;
    for (i = 0; i < n; ++i) {
        acc += (int32_t)weight[i] * x[i];
    }
    return acc;
}

/* One output of a later layer: int16 weights times int16 activations. */
static int32_t dot_hidden(const int16_t *weight, int32_t bias, const int16_t *h, uint16_t n)
{
    int32_t acc = bias;
    uint16_t i;
    for (i = 0; i < n; ++i) {
        acc += (int32_t)weight[i] * (int32_t)h[i];
    }
    return acc;
}

void pqlf_infer(const int32_t *inputs, int32_t *outputs)
{
    int32_t x[PQLF_N_INPUTS];
    int16_t act[PQLF_ACT_BUFFERS][PQLF_ACT_BUFFER_LEN];
    uint16_t l;
    uint16_t o;
    for (o = 0; o < PQLF_N_INPUTS; ++o) {
        x[o] = clamp_input(inputs[o], pqlf_input_low[o], pqlf_input_high[o]);
    }
    for (l = 0; l < PQLF_N_LAYERS; ++l) {
        const pqlf_layer_t *layer = &pqlf_layers[l];
        const int16_t *src = act[(l + 1u) % PQLF_ACT_BUFFERS];
        int16_t *dst = act[l % PQLF_ACT_BUFFERS];
        for (o = 0; o < layer->n_out; ++o) {
            const int16_t *row = layer->weight + (uint32_t)o * layer->n_in;
            const int32_t acc = (l == 0) ? dot_inputs(row, layer->bias[o], x, layer->n_in)
                                         : dot_hidden(row, layer->bias[o], src, layer->n_in);
            if (l + 1u == PQLF_N_LAYERS) {
                outputs[o] = acc;
            } else {
                dst[o] = requantize(acc, layer->multiplier[o], layer->shift[o]); /* per output unit */
            }
        }
    }
}

uint16_t pqlf_argmax(const int32_t *values, uint16_t n)
{
    uint16_t best = 0;
    uint16_t i;
    for (i = 1; i < n; ++i) {
        if (values[i] > values[best]) {
            best = i;
        }
    }
    return best;
}

uint16_t pqlf_predict(const int32_t *inputs)
{
    int32_t outputs[PQLF_N_OUTPUTS];
    pqlf_infer(inputs, outputs);
    return pqlf_argmax(outputs, PQLF_N_OUTPUTS);
}

#if PQLF_N_INPUTS == 3
uint8_t pqlf_classify_cm(uint16_t left_cm, uint16_t front_cm, uint16_t right_cm)
{
    int32_t inputs[3];
    inputs[0] = left_cm;
    inputs[1] = front_cm;
    inputs[2] = right_cm;
    return (uint8_t)pqlf_predict(inputs);
}
#endif

#if PQLF_HAS_GOAL_INPUTS
uint8_t pqlf_classify_goal(uint16_t left_cm, uint16_t front_cm, uint16_t right_cm, int32_t goal_bearing_mrad,
                           int32_t goal_distance_cm)
{
    int32_t inputs[5];
    inputs[0] = left_cm;
    inputs[1] = front_cm;
    inputs[2] = right_cm;
    inputs[3] = goal_bearing_mrad;
    inputs[4] = goal_distance_cm;
    return (uint8_t)pqlf_predict(inputs);
}
#endif

#if PQLF_HAS_CLASS_TABLE
const char *pqlf_class_name(uint8_t class_id) { return class_id < PQLF_N_CLASSES ? pqlf_class_names[class_id] : "?"; }

int16_t pqlf_class_steering_deg(uint8_t class_id)
{
    return class_id < PQLF_N_CLASSES ? pqlf_class_steering[class_id] : PQLF_STEER_TO_GOAL;
}
#endif
