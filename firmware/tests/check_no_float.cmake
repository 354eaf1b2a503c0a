# The display core must not use floating point at all (no FPU context in the scan interrupt, no
# soft-float library on FPU-less parts): compile it soft-float for Cortex-M4 and fail on any call
# into the floating-point runtime. Run: cmake -DCC=... -DNM=... -DINC=a;b -DSRC=x.c;y.c -DOUT=dir -P this.
cmake_minimum_required(VERSION 3.20)
set(allowed __aeabi_uldivmod __aeabi_ldivmod __aeabi_uidiv __aeabi_uidivmod __aeabi_idiv __aeabi_idivmod
    __aeabi_lmul __aeabi_llsl __aeabi_llsr __aeabi_lasr)
set(incs "")
foreach(i IN LISTS INC)
  list(APPEND incs -I${i})
endforeach()
file(MAKE_DIRECTORY ${OUT})
set(bad "")
foreach(src IN LISTS SRC)
  get_filename_component(name ${src} NAME_WE)
  set(obj ${OUT}/${name}.o)
  execute_process(COMMAND ${CC} -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -Os -std=c11 -Wall -Wextra -Werror -pedantic
                          ${incs} -c ${src} -o ${obj}
                  RESULT_VARIABLE rc ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "compiling ${src} failed:\n${err}")
  endif()
  execute_process(COMMAND ${NM} -u ${obj} OUTPUT_VARIABLE syms)
  string(REGEX MATCHALL "__aeabi_[a-z0-9_]+" calls "${syms}")
  foreach(c IN LISTS calls)
    if(NOT c IN_LIST allowed AND NOT c MATCHES "^__aeabi_mem")
      list(APPEND bad "${name}: ${c}")
    endif()
  endforeach()
endforeach()
if(bad)
  string(REPLACE ";" "\n" bad "${bad}")
  message(FATAL_ERROR "floating point (or unexpected runtime calls) in the display core:\n${bad}")
endif()
message(STATUS "display core: no floating point")
