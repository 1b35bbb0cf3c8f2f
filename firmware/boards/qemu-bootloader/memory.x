/* The bootloader of the QEMU update demo (mps2-an386). ZBT SSRAM1 (4 MiB of RAM at 0x0) stands
   in for the flash; the partitions are those of firmware/boards/qemu-partitions.rs, which
   firmware/image/tests/memory_x.rs checks this file against. FLASH is the BOOTLOADER partition: the bootloader's own
   code, where the core takes its vector table at reset. */
MEMORY
{
  BOOTLOADER       : ORIGIN = 0x00000000, LENGTH = 32K
  BOOTLOADER_STATE : ORIGIN = 0x00008000, LENGTH = 8K
  ACTIVE           : ORIGIN = 0x00010000, LENGTH = 256K
  DFU              : ORIGIN = 0x00050000, LENGTH = 258K
  FLASH            : ORIGIN = 0x00000000, LENGTH = 32K
  RAM              : ORIGIN = 0x20000000, LENGTH = 128K
}
