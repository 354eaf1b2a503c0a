"""Firmware update, host side. So far the image format (protocol/FIRMWARE_IMAGE.md):

    image  write_image(), read_image() -> FirmwareImage; refusals are UserError, one line each
    pack   `python -m latpanel.flash.pack`: the build's packer (make firmware writes latpanel.lpfw)
"""
from .image import (BOARD_HOST, BOARD_IDS, BOARD_STM32F4, FORMAT_VERSION, HEADER_SIZE, MAGIC, FirmwareImage,
                    read_image, write_image)

__all__ = ["MAGIC", "FORMAT_VERSION", "HEADER_SIZE", "BOARD_HOST", "BOARD_STM32F4", "BOARD_IDS", "FirmwareImage",
           "read_image", "write_image"]
