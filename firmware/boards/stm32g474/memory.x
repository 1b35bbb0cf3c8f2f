/* STM32G474RET6 (DS12288), single-bank mode: 512 KiB flash; 128 KiB SRAM as SRAM1 (80 KiB) +
   SRAM2 (16 KiB) + CCM SRAM (32 KiB) aliased contiguously from 0x20000000 (RM0440 §2.2). */
/* Checked against vlca-image's ChipId::memory_map, the one memory map of the tree, by
   firmware/image/tests/memory_x.rs. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 512K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

/* The vlca image header (vlca-image: HEADER_OFFSET = 0x400, HEADER_LEN = 64) at a fixed offset
   after the vector table; code starts after it. */
_stext = ORIGIN(FLASH) + 0x440;
SECTIONS
{
  .image_header ORIGIN(FLASH) + 0x400 :
  {
    KEEP(*(.image_header));
  } > FLASH
} INSERT AFTER .vector_table;
