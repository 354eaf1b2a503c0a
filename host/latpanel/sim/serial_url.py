"""Makes `sim://` URLs work in pyserial: importing this module registers latpanel.sim's handler."""
import serial

if "latpanel.sim" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("latpanel.sim")
