# The USB device core (firmware/src/usb) and the host port's controller model: chapter 9 and the
# stream into the real engine (tests/test_usb.c), the core's builds with every compiler, and its
# includes. Included by firmware/CMakeLists.txt after tests/device.cmake (LP_STRICT, the layout
# header, LP_DEVICE_SOURCES and LP_HOST_PORT_SOURCES exist).

lp_components(LP_USB_SOURCES LP_USB_INCLUDE usb)
lp_components(LP_HOST_USB_SOURCES LP_HOST_USB_INCLUDE host_usb)
set(LP_SRC_USB ${CMAKE_CURRENT_SOURCE_DIR}/src/usb)

set(LP_USB_SUITES powered_default address configuration status halt halt_keeps_data interfaces descriptors zlp
    control_protocol unsupported_stall stream_each_interface stream_switch stream_out_nak stream_tx_full
    stream_zlp stream_bus_reset)
# lp_usb_test(name defines extra_suites...): one test program of a build of the core.
function(lp_usb_test name defines)
  set(exe lp_test_usb_${name})
  add_executable(${exe} tests/test_usb.c tests/lp_display_double.c tests/lp_test.c ${LP_USB_SOURCES}
                 ${LP_HOST_USB_SOURCES} ${LP_DEVICE_SOURCES} ${LP_BOOT_SOURCES} ${LP_HOST_PORT_SOURCES})
  add_dependencies(${exe} lp_layout_${LP_DEVICE_LAYOUT_NAME})
  target_include_directories(${exe} PRIVATE tests ${layout_dir} ${LP_SRC_CORE} ${CMAKE_CURRENT_SOURCE_DIR}/src
                             ${LP_SRC_BOOT} ${LP_PORT_HOST} ${LP_SRC_USB})
  if(defines)
    target_compile_definitions(${exe} PRIVATE ${defines})
  endif()
  target_link_libraries(${exe} PRIVATE lp_protocol_test)
  foreach(suite IN LISTS LP_USB_SUITES ARGN)
    add_test(NAME usb.${name}.${suite} COMMAND ${exe} ${suite})
  endforeach()
endfunction()
# all: the composite the host port serves; cdc_hid: a build within the STM32F4 OTG_FS's three IN
# endpoints (lp_usb_config.h), whose requests and stream must work the same way (the application);
lp_usb_test(all "" cdc_requests hid_requests hid_framing boot_hid_break msos20)
lp_usb_test(cdc_hid LP_USB_WITH_VENDOR=0 cdc_requests hid_requests hid_framing boot_hid_break)
# cdc: the STM32F4 bootloader's build (firmware.mk's FW_BOOT_CFLAGS), CDC-ACM alone.
lp_usb_test(cdc "LP_USB_WITH_VENDOR=0;LP_USB_WITH_HID=0" cdc_requests)

# The core as a board compiles it, with the strict flags (objects only: no host header needed).
lp_builds_tests(usb -I${LP_SRC_USB} -I${LP_CORE_DIR} -c ${LP_USB_SOURCES})
add_test(NAME core.includes.usb
         COMMAND ${CMAKE_COMMAND} -DDIR=${LP_SRC_USB} -P ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_core_includes.cmake)
