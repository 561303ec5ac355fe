cmake_minimum_required(VERSION 3.16)
project(ecs_firmware_bridge LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
add_compile_options(-Wall -Wextra -Werror=return-type)

# LCM comes from the `lcm` wheel (headers, liblcm, lcm-gen and a CMake config); pass -Dlcm_DIR=<site-packages>/lib/lcm/cmake.
find_package(lcm 1.5 REQUIRED CONFIG)
find_package(GTest REQUIRED)

# C++ message types, generated from the repository's lcmtypes/ into the build tree (never committed).
set(ECS_LCMTYPES_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../lcmtypes")
file(GLOB ECS_LCM_FILES CONFIGURE_DEPENDS "${ECS_LCMTYPES_DIR}/*.lcm")
set(ECS_GEN_DIR "${CMAKE_CURRENT_BINARY_DIR}/lcmtypes")
set(ECS_GEN_HEADERS)
foreach(lcm_file ${ECS_LCM_FILES})
  get_filename_component(type_name ${lcm_file} NAME_WE)
  list(APPEND ECS_GEN_HEADERS "${ECS_GEN_DIR}/ecs_lcm/${type_name}.hpp")
endforeach()
add_custom_command(
  OUTPUT ${ECS_GEN_HEADERS}
  COMMAND lcm-gen --cpp --cpp-std c++11 --cpp-hpath "${ECS_GEN_DIR}" ${ECS_LCM_FILES}
  DEPENDS ${ECS_LCM_FILES}
  COMMENT "lcm-gen: C++ types from lcmtypes/")
add_custom_target(ecs_lcmtypes_gen DEPENDS ${ECS_GEN_HEADERS})

add_library(ecs_lcmtypes INTERFACE)
add_dependencies(ecs_lcmtypes ecs_lcmtypes_gen)
# SYSTEM: generated code is not ours to warn about.
target_include_directories(ecs_lcmtypes SYSTEM INTERFACE "${ECS_GEN_DIR}")
target_link_libraries(ecs_lcmtypes INTERFACE lcm)

add_library(ecs_bridge_headers INTERFACE)
target_include_directories(ecs_bridge_headers INTERFACE "${CMAKE_CURRENT_SOURCE_DIR}/include")

enable_testing()
add_executable(test_lcmtypes test/test_lcmtypes.cpp)
target_link_libraries(test_lcmtypes PRIVATE ecs_lcmtypes ecs_bridge_headers GTest::gtest_main)
include(GoogleTest)
gtest_discover_tests(test_lcmtypes)
