/* SPDX-License-Identifier: MIT */
/*
 * pqlf_stage_marks.h - included (gcc -include) before the controller step by the cost image's staged
 * build only: each PQLF_STAGE_MARK(n) in pqlf_controller.c stores SysTick's current value, so
 * pqlf_controller_cost.c can tell where a tick's instructions go. A mark costs a load and a store (and
 * the address's literal load); the cost main subtracts one empty read span per stage.
 */
#ifndef PQLF_STAGE_MARKS_H
#define PQLF_STAGE_MARKS_H

#include <stdint.h>

#define PQLF_STAGES 4u
extern volatile uint32_t pqlf_stage_at[PQLF_STAGES + 1u];
#define PQLF_STAGE_MARK(n) (pqlf_stage_at[(n)] = *(volatile uint32_t *)0xE000E018u)

#endif
