# Run after lcm-gen --cpp: every string's decoded length must be >= 1 (LCM counts the trailing NUL).
#
# lcm-gen 1.5's C++ decoders check only `len > maxlen - pos`; a negative length passes, and `assign(len - 1)` then
# throws std::length_error or, for INT32_MIN (len - 1 wraps to INT32_MAX), copies 2 GB and crashes. One 31-byte
# datagram must not end the process that owns the safety limits, so the check is completed here, in every header.
cmake_minimum_required(VERSION 3.16)
# Usage: cmake -DGEN_DIR=<lcm-gen's ecs_lcm folder> -P harden_lcmtypes.cmake
file(GLOB headers "${GEN_DIR}/*.hpp")
if(NOT headers)
  message(FATAL_ERROR "harden_lcmtypes: no headers in '${GEN_DIR}'")
endif()
foreach(header ${headers})
  file(READ "${header}" text)
  string(REGEX MATCHALL "int32_t __[A-Za-z0-9_]+_len__" declared "${text}")
  list(LENGTH declared num_strings)
  string(REGEX REPLACE "if\\((__[A-Za-z0-9_]+_len__) > maxlen - pos\\) return -1;"
         "if(\\1 < 1 || \\1 > maxlen - pos) return -1;" text "${text}")
  string(REGEX MATCHALL "if\\(__[A-Za-z0-9_]+_len__ < 1 \\|\\| " guarded "${text}")
  list(LENGTH guarded num_guarded)
  if(NOT num_guarded EQUAL num_strings)
    message(FATAL_ERROR "harden_lcmtypes: ${header} has ${num_strings} string lengths but ${num_guarded} guarded "
                        "checks; lcm-gen's output changed, update firmware_bridge/cmake/harden_lcmtypes.cmake")
  endif()
  file(WRITE "${header}" "${text}")
endforeach()
