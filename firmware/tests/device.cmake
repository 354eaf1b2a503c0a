# The protocol side of the core: lp_core.c, lp_device.c and its companions, the
# host port's link/clock/flash, the host firmware executable, and their tests. Included by
# firmware/CMakeLists.txt, so LP_STRICT, LP_SAN_FLAGS, LP_GEN_DIR and the protocol libraries exist.

set(LP_DEVICE_LAYOUT ${CMAKE_CURRENT_SOURCE_DIR}/../hw_layouts/quad1024.json CACHE FILEPATH
    "layout built into the host firmware and the device tests")
set(LP_SRC_CORE ${CMAKE_CURRENT_SOURCE_DIR}/src/core)
set(LP_SRC_BOOT ${CMAKE_CURRENT_SOURCE_DIR}/src/boot)
set(LP_PORT_HOST ${CMAKE_CURRENT_SOURCE_DIR}/ports/host)
# The application reads the installed image's record (INFO firmware_version): lp_image.c is part
# of it; the bootloader is lp_image.c with lp_boot*.c.
set(LP_DEVICE_SOURCES ${LP_SRC_CORE}/lp_core.c ${LP_SRC_CORE}/lp_device.c ${LP_SRC_CORE}/lp_frames.c
    ${LP_SRC_CORE}/lp_patterns.c ${LP_SRC_BOOT}/lp_image.c)
set(LP_BOOT_SOURCES ${LP_SRC_BOOT}/lp_boot.c ${LP_SRC_BOOT}/lp_boot_slot.c)
set(LP_HOST_PORT_SOURCES ${LP_PORT_HOST}/lp_port_host_link.c ${LP_PORT_HOST}/lp_port_host_misc.c)

# The layout header, generated at build time from the layout file (never committed). One directory
# per layout, so that tests can be built for several.
function(lp_layout_header json outvar)
  get_filename_component(name ${json} NAME_WE)
  set(dir ${LP_GEN_DIR}/layout-${name})
  if(NOT TARGET lp_layout_${name})
    add_custom_command(
      OUTPUT ${dir}/lp_layout.h
      COMMAND ${CMAKE_COMMAND} -E make_directory ${dir}
      COMMAND ${Python3_EXECUTABLE} -m latpanel layout export ${json} --format c -o ${dir}/lp_layout.h
      DEPENDS ${json}
      COMMENT "Generating lp_layout.h from ${name}"
      VERBATIM)
    add_custom_target(lp_layout_${name} ALL DEPENDS ${dir}/lp_layout.h)
  endif()
  set(${outvar} ${dir} PARENT_SCOPE)
endfunction()

# The device tests with the display double, for the default layout and the two others (different
# cell counts and module counts exercise the sizing).
set(LP_DEVICE_TEST_LAYOUTS ${LP_DEVICE_LAYOUT}
    ${CMAKE_CURRENT_SOURCE_DIR}/../hw_layouts/hex256.json
    ${CMAKE_CURRENT_SOURCE_DIR}/../hw_layouts/rect512.json)
list(REMOVE_DUPLICATES LP_DEVICE_TEST_LAYOUTS)
set(LP_DEVICE_SUITES handshake frame rgb565 nak_frame_data nak_present nak_not_ready nak_packets
    nak_requests credits credits_random blank_timeout patterns walk stats settings tx_flush bounds
    host_port)
foreach(json IN LISTS LP_DEVICE_TEST_LAYOUTS)
  lp_layout_header(${json} layout_dir)
  get_filename_component(name ${json} NAME_WE)
  set(exe lp_test_device_${name})
  add_executable(${exe} tests/test_device.c tests/lp_display_double.c tests/lp_test.c
                 ${LP_DEVICE_SOURCES} ${LP_HOST_PORT_SOURCES})
  add_dependencies(${exe} lp_layout_${name})
  target_include_directories(${exe} PRIVATE tests ${layout_dir} ${LP_SRC_CORE} ${CMAKE_CURRENT_SOURCE_DIR}/src
                             ${LP_SRC_BOOT} ${LP_PORT_HOST})
  target_link_libraries(${exe} PRIVATE lp_protocol_test) # strict flags and sanitizers come with it
  foreach(suite IN LISTS LP_DEVICE_SUITES)
    add_test(NAME device.${name}.${suite} COMMAND ${exe} ${suite})
  endforeach()
endforeach()

# The core as the STM32 build compiles it: arm-none-eabi-gcc, Cortex-M4, -Os, strict (skipped when
# the cross compiler is missing). Objects only: this shows the device code needs no host header.
lp_layout_header(${LP_DEVICE_LAYOUT} layout_dir)
get_filename_component(LP_DEVICE_LAYOUT_NAME ${LP_DEVICE_LAYOUT} NAME_WE)
foreach(cc IN ITEMS gcc clang arm-none-eabi-gcc)
  if(cc STREQUAL "arm-none-eabi-gcc")
    set(exe ${LP_ARM_GCC})
    set(extra -mcpu=cortex-m4 -mthumb -Os)
  elseif(cc STREQUAL "clang")
    set(exe ${LP_CLANG})
    set(extra -O2)
  else()
    set(exe ${LP_GCC})
    set(extra -O2)
  endif()
  set(dir ${CMAKE_CURRENT_BINARY_DIR}/device-${cc})
  file(MAKE_DIRECTORY ${dir})
  if(exe)
    add_test(NAME device.builds.${cc}
             COMMAND ${exe} ${extra} -std=c11 ${LP_STRICT} -I${layout_dir} -I${LP_SRC_CORE}
                     -I${CMAKE_CURRENT_SOURCE_DIR}/src -I${LP_SRC_BOOT} -I${LP_CORE_DIR} -c ${LP_DEVICE_SOURCES}
             WORKING_DIRECTORY ${dir})
    # The bootloader core with the codec, as the STM32F4's sector-0 build compiles it: only
    # lp_port.h, the codec and lp_image, no layout, no display.
    set(bdir ${CMAKE_CURRENT_BINARY_DIR}/boot-${cc})
    file(MAKE_DIRECTORY ${bdir})
    add_test(NAME boot.builds.${cc}
             COMMAND ${exe} ${extra} -std=c11 ${LP_STRICT} -I${CMAKE_CURRENT_SOURCE_DIR}/src -I${LP_SRC_BOOT}
                     -I${LP_CORE_DIR} -c ${LP_SRC_BOOT}/lp_image.c ${LP_BOOT_SOURCES}
             WORKING_DIRECTORY ${bdir})
  else()
    add_test(NAME device.builds.${cc} COMMAND ${CMAKE_COMMAND} -E echo "${cc} not installed")
    set_tests_properties(device.builds.${cc} PROPERTIES SKIP_REGULAR_EXPRESSION "not installed")
    add_test(NAME boot.builds.${cc} COMMAND ${CMAKE_COMMAND} -E echo "${cc} not installed")
    set_tests_properties(boot.builds.${cc} PROPERTIES SKIP_REGULAR_EXPRESSION "not installed")
  endif()
endforeach()
add_test(NAME core.includes.boot
         COMMAND ${CMAKE_COMMAND} -DDIR=${LP_SRC_BOOT} -P ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_core_includes.cmake)

# The bootloader (and the application's update side) on the host port: in-memory pipe, in-RAM
# flash, the display double.
set(LP_BOOT_SUITES image_header image_state slot_geometry update_sequence get_slot naks_begin naks_erase
    naks_write naks_verify_boot naks_other packet_errors handover never_boots_bad power_cut
    app_enter_bootloader app_update_messages app_info)
add_executable(lp_test_boot tests/test_boot.c tests/lp_display_double.c tests/lp_test.c
               ${LP_DEVICE_SOURCES} ${LP_BOOT_SOURCES} ${LP_HOST_PORT_SOURCES})
add_dependencies(lp_test_boot lp_layout_${LP_DEVICE_LAYOUT_NAME})
target_include_directories(lp_test_boot PRIVATE tests ${layout_dir} ${LP_SRC_CORE} ${CMAKE_CURRENT_SOURCE_DIR}/src
                           ${LP_SRC_BOOT} ${LP_PORT_HOST})
target_link_libraries(lp_test_boot PRIVATE lp_protocol_test)
foreach(suite IN LISTS LP_BOOT_SUITES)
  add_test(NAME boot.${suite} COMMAND lp_test_boot ${suite})
endforeach()
# The whole of src/core (device and display); the display's lock-free hand-over to the scan
# interrupt uses <stdatomic.h>'s signal fence, a freestanding C11 header.
add_test(NAME core.includes.core
         COMMAND ${CMAKE_COMMAND} -DDIR=${LP_SRC_CORE} -DEXTRA_ALLOWED=stdatomic.h
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/tests/check_core_includes.cmake)

# The host firmware: serves the protocol on stdin/stdout (or a pty) with the real display, once the
# display side exists (it is being written alongside: firmware/src/core/lp_display.c).
set(LP_DISPLAY_C ${LP_SRC_CORE}/lp_display.c)
if(EXISTS ${LP_DISPLAY_C})
  file(GLOB LP_DISPLAY_SOURCES CONFIGURE_DEPENDS ${LP_SRC_CORE}/lp_display.c ${LP_SRC_CORE}/lp_color*.c
       ${LP_SRC_CORE}/lp_bitplanes*.c ${LP_SRC_CORE}/lp_scan*.c)
  set(LP_HOST_DRIVE ${LP_PORT_HOST}/lp_port_host_drive.c)
  # The host port's boot ROM (choosing bootloader or application at each reset), once it exists.
  set(LP_HOST_BOOT_ROM "")
  if(EXISTS ${LP_PORT_HOST}/lp_host_boot.c)
    set(LP_HOST_BOOT_ROM ${LP_PORT_HOST}/lp_host_boot.c)
  endif()
  add_library(lp_host_firmware_core STATIC ${LP_DEVICE_SOURCES} ${LP_DISPLAY_SOURCES} ${LP_HOST_PORT_SOURCES}
              ${LP_HOST_DRIVE} ${LP_BOOT_SOURCES} ${LP_HOST_BOOT_ROM})
  add_dependencies(lp_host_firmware_core lp_layout_${LP_DEVICE_LAYOUT_NAME})
  target_include_directories(lp_host_firmware_core PUBLIC ${layout_dir} ${LP_SRC_CORE}
                             ${CMAKE_CURRENT_SOURCE_DIR}/src ${LP_SRC_BOOT} ${LP_PORT_HOST})
  target_link_libraries(lp_host_firmware_core PUBLIC lp_protocol_test)
  add_executable(latpanel_fw_host ${LP_PORT_HOST}/main.c)
  target_link_libraries(latpanel_fw_host PRIVATE lp_host_firmware_core)
  add_executable(lp_test_device_e2e tests/test_device_e2e.c tests/lp_test.c)
  target_include_directories(lp_test_device_e2e PRIVATE tests)
  target_link_libraries(lp_test_device_e2e PRIVATE lp_host_firmware_core)
  add_test(NAME device.e2e.real_display COMMAND lp_test_device_e2e)
  # The executable itself: HELLO on stdin, INFO on stdout.
  add_test(NAME device.e2e.host_firmware_stdio COMMAND lp_test_device_e2e --firmware $<TARGET_FILE:latpanel_fw_host>)
else()
  add_test(NAME device.e2e.real_display COMMAND ${CMAKE_COMMAND} -E echo "lp_display.c not there yet")
  set_tests_properties(device.e2e.real_display PROPERTIES SKIP_REGULAR_EXPRESSION "not there yet")
endif()
