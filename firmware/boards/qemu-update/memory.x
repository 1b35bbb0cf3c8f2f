/* The QEMU image linked for the ACTIVE partition of the update demo (this crate builds
   firmware/boards/qemu/src/main.rs with feature `update`). ZBT SSRAM1 at 0x0 stands in for the flash; the
   bootloader (firmware/boards/qemu-bootloader) sits below ACTIVE. The partitions are those of
   firmware/boards/qemu-partitions.rs, which firmware/image/tests/memory_x.rs checks this file
   against. */
MEMORY
{
  BOOTLOADER       : ORIGIN = 0x00000000, LENGTH = 32K
  BOOTLOADER_STATE : ORIGIN = 0x00008000, LENGTH = 8K
  ACTIVE           : ORIGIN = 0x00010000, LENGTH = 256K
  DFU              : ORIGIN = 0x00050000, LENGTH = 258K
  FLASH            : ORIGIN = 0x00010000, LENGTH = 256K
  RAM              : ORIGIN = 0x20000000, LENGTH = 128K
}

/* The vlca image header at its fixed offset after the vector table, as in memory.x. */
_stext = ORIGIN(FLASH) + 0x440;
SECTIONS
{
  .image_header ORIGIN(FLASH) + 0x400 :
  {
    KEEP(*(.image_header));
  } > FLASH
} INSERT AFTER .vector_table;
