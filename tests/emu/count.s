    @ Known instruction counts for tests/test_emu_machine.py: a 10-pass loop of 16- and 32-bit
    @ encodings, then a register read at a point where the count is worked out by hand.
    .syntax unified
    .thumb
    .word 0x20001000
    .word start + 1
start:
    movs r0, #10
loop:
    subs r0, #1
    movw r1, #5
    bne loop
    ldr r2, =0x40000000
    ldr r3, [r2]
    b .
    .ltorg
