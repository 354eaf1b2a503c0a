@ bench/emu_engine.py's program: a compute-bound loop (a load, three data-processing instructions,
@ a store and a branch per pass) with nothing to wait for, no peripheral, no interrupt.
.syntax unified
.cpu cortex-m4
.thumb
.word 0x20001000
.word reset + 1
.thumb_func
reset:
  ldr r0, =0x20000100
  movs r1, #0
loop:
  ldr r2, [r0]
  adds r2, r2, r1
  eor r2, r2, r1, lsl #3
  str r2, [r0]
  adds r1, #1
  b loop
