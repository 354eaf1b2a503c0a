"""Firmware update, host side (protocol/FIRMWARE_IMAGE.md, protocol/SPEC.md section 8):

    image   write_image(), read_image() -> FirmwareImage; refusals are UserError, one line each
    pack    `python -m latpanel.flash.pack`: the build's packer (make firmware writes latpanel.lpfw)
    update  flash(port, image, ...) / Updater: the update over an open pyserial-like port
            (`latpanel flash`); imported on use, like dfu (the ROM DfuSe path, `--dfu`)
"""
from .image import (BOARD_HOST, BOARD_IDS, BOARD_STM32F4, FORMAT_VERSION, HEADER_SIZE, MAGIC, FirmwareImage,
                    read_image, write_image)

__all__ = ["MAGIC", "FORMAT_VERSION", "HEADER_SIZE", "BOARD_HOST", "BOARD_STM32F4", "BOARD_IDS", "FirmwareImage",
           "read_image", "write_image"]
