/* QEMU mps2-an386 (ARM Application Note 386: Cortex-M4 on the MPS2 board).
   ZBT SSRAM1 at 0x00000000 holds the image (QEMU loads the ELF there and the core boots from it);
   ZBT SSRAM2/3 at 0x20000000 is the RAM. Sizes kept to the STM32G474's so that an image that
   links here also fits the larger board; the G431 limits are checked by build-all.sh. */
/* Checked against vlca-image's ChipId::memory_map, the one memory map of the tree, by
   firmware/image/tests/memory_x.rs. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 512K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

/* The vlca image header (vlca-image: HEADER_OFFSET = 0x400, HEADER_LEN = 64) sits at a fixed
   offset after the vector table; code starts after it. */
_stext = ORIGIN(FLASH) + 0x440;
SECTIONS
{
  .image_header ORIGIN(FLASH) + 0x400 :
  {
    KEEP(*(.image_header));
  } > FLASH
} INSERT AFTER .vector_table;
