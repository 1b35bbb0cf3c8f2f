/* STM32G431CBU6 (DS12589): 128 KiB flash; 32 KiB SRAM as SRAM1 (16 KiB) + SRAM2 (6 KiB) + CCM SRAM
   (10 KiB) aliased contiguously from 0x20000000 (RM0440 §2.2). */
/* Checked against vlca-image's ChipId::memory_map, the one memory map of the tree, by
   firmware/image/tests/memory_x.rs. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 128K
  RAM   : ORIGIN = 0x20000000, LENGTH = 32K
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
