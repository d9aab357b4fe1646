/* Sections of the MPS2 processor-in-the-loop images, after the MEMORY of
 * mps2_an385.ld / mps2_an386.ld. Code and constants in CODE, .data loaded
 * there and copied to RAM at reset, the main stack at the top of RAM. */
_stack_size = DEFINED(_stack_size) ? _stack_size : 8K;
_estack = ORIGIN(RAM) + LENGTH(RAM);
_sstack = _estack - _stack_size;
ENTRY(Reset_Handler)
SECTIONS
{
  .isr_vector ORIGIN(CODE) : { KEEP(*(.isr_vector)) } > CODE
  .text : { *(.text*) *(.rodata*) . = ALIGN(4); } > CODE
  .ARM.extab : { *(.ARM.extab*) } > CODE
  .ARM.exidx : { *(.ARM.exidx*) } > CODE
  _sidata = LOADADDR(.data);
  .data : { _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > CODE
  .bss (NOLOAD) : { _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM
  ASSERT(_ebss <= _sstack, "data and bss overlap the stack")
  ASSERT(ADDR(.isr_vector) == 0, "the vector table must be at 0 (VTOR at reset)")
}
