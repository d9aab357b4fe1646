/* MPS2 with the AN385 FPGA image (Cortex-M3), as QEMU 7.2's mps2-an385
 * maps it (hw/arm/mps2.c; `info mtree`): ZBT SSRAM1, 4 MiB at 0x00000000,
 * holds the code (on the board the motherboard controller loads it there
 * from the SD card; the image treats it as its flash); ZBT SSRAM2&3, 4 MiB
 * at 0x20000000, is the data RAM. The mirrors above each (0x00400000,
 * 0x20400000), the 16 KiB block RAM at 0x01000000 and the 16 MiB PSRAM at
 * 0x21000000 are not used. */
MEMORY
{
  CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}
INCLUDE mps2_sections.ld
