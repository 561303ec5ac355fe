cmake_minimum_required(VERSION 3.16)
project(ecs_firmware_bridge LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()
add_compile_options(-Wall -Wextra -Werror=return-type)
# lcm_coretypes.h decodes double arrays through int64_t pointers. Under strict aliasing GCC 12 at -O2 may then
# drop the writes: decoded poses came out as zeros. LCM's own build uses -fno-strict-aliasing; so must we.
add_compile_options(-fno-strict-aliasing)

# LCM comes from the `lcm` wheel (headers, liblcm, lcm-gen and a CMake config); pass -Dlcm_DIR=<site-packages>/lib/lcm/cmake.
find_package(lcm 1.5 REQUIRED CONFIG)
find_package(GTest REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenSSL REQUIRED)  # HMAC-SHA256 of the client's targets and requests (src/auth.cpp)
find_package(Poco REQUIRED COMPONENTS Foundation Net XML)  # the NetFT box's configuration page (src/netft_box.cpp)
option(ECS_WITH_LIBFRANKA "Build the libfranka (real Panda) backend; needs libfranka 0.9 (-DFranka_DIR=...)" OFF)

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
  COMMAND ${CMAKE_COMMAND} "-DGEN_DIR=${ECS_GEN_DIR}/ecs_lcm" -P "${CMAKE_CURRENT_SOURCE_DIR}/cmake/harden_lcmtypes.cmake"
  DEPENDS ${ECS_LCM_FILES} "${CMAKE_CURRENT_SOURCE_DIR}/cmake/harden_lcmtypes.cmake"
  COMMENT "lcm-gen: C++ types from lcmtypes/")
add_custom_target(ecs_lcmtypes_gen DEPENDS ${ECS_GEN_HEADERS})

add_library(ecs_lcmtypes INTERFACE)
add_dependencies(ecs_lcmtypes ecs_lcmtypes_gen)
# SYSTEM: generated code is not ours to warn about.
target_include_directories(ecs_lcmtypes SYSTEM INTERFACE "${ECS_GEN_DIR}")
target_link_libraries(ecs_lcmtypes INTERFACE lcm)

# Everything backend-independent, in a library the tests link.
add_library(ecs_bridge_core STATIC src/pose.cpp src/guard.cpp src/interpolator.cpp src/netft.cpp src/config.cpp
            src/twin_arm.cpp src/bridge.cpp src/process_watch.cpp src/auth.cpp src/netft_box.cpp)
target_include_directories(ecs_bridge_core PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/include")
target_link_libraries(ecs_bridge_core PUBLIC ecs_lcmtypes Eigen3::Eigen OpenSSL::Crypto Poco::Net Poco::XML)

add_executable(firmware_bridge src/main.cpp)
target_link_libraries(firmware_bridge PRIVATE ecs_bridge_core)
# `cmake --install build/firmware_bridge` -> <prefix>/bin/firmware_bridge, where an installed ecs-bridge finds it.
# Installed, it finds liblcm and libfranka in a venv it is installed into (<venv>/bin: the lcm wheel's lib/ and the
# bundle's lib/, tools/bundle.py), else where they were linked from on this machine (without an install RPATH,
# CMake strips the build's and the binary finds neither).
set_target_properties(firmware_bridge PROPERTIES
  INSTALL_RPATH "\$ORIGIN/../lib/python3.11/site-packages/lib;\$ORIGIN/../lib"
  INSTALL_RPATH_USE_LINK_PATH TRUE)
install(TARGETS firmware_bridge RUNTIME DESTINATION bin)

if(ECS_WITH_LIBFRANKA)
  # `make setup` configures a second build (build/firmware_bridge_franka) against libfranka 0.9.2: the system's, or
  # the vendored one (tools/build-libfranka.sh). 0.10+ speak to the Franka Research 3 only.
  find_package(Franka 0.9 REQUIRED)
  if(NOT Franka_VERSION VERSION_LESS 0.10)
    message(FATAL_ERROR "libfranka ${Franka_VERSION} found; the Panda needs 0.9.x (set Franka_DIR)")
  endif()
  add_library(ecs_franka_arm STATIC src/franka_arm.cpp)
  target_link_libraries(ecs_franka_arm PUBLIC ecs_bridge_core Franka::Franka)
  target_link_libraries(firmware_bridge PRIVATE ecs_franka_arm)
  target_compile_definitions(firmware_bridge PRIVATE ECS_WITH_LIBFRANKA=1)
endif()
option(ECS_TWIN_TESTS "Build the backend-independent and twin tests" ON)
# libfranka's source tree (tools/build-libfranka.sh extracts it): its protocol headers for the fake FCI peer
set(ECS_LIBFRANKA_SOURCE_DIR "" CACHE PATH "libfranka source tree, for the franka backend's tests")

enable_testing()
include(GoogleTest)
if(ECS_TWIN_TESTS)
foreach(test_name test_lcmtypes test_guard test_interpolator test_netft test_config test_silence_timer test_process_watch
                  test_fuzz_handlers test_auth test_netft_box test_arm_error test_twin_arm)
  add_executable(${test_name} test/${test_name}.cpp)
  target_link_libraries(${test_name} PRIVATE ecs_bridge_core GTest::gtest_main)
  target_compile_definitions(${test_name} PRIVATE ECS_SOURCE_DIR="${CMAKE_CURRENT_SOURCE_DIR}/.."
                             ECS_TWIN_FLAGS="${CMAKE_CURRENT_BINARY_DIR}/twin.flags")
  gtest_discover_tests(${test_name})
endforeach()
endif()

# The franka backend against a fake FCI peer speaking libfranka's protocol (test/franka/): run one at a time, as
# each takes the FCI command port 1337 on 127.0.0.1.
if(ECS_WITH_LIBFRANKA AND ECS_LIBFRANKA_SOURCE_DIR)
  add_library(ecs_fake_fcimodels SHARED test/franka/fake_fcimodels.cpp)
  target_include_directories(ecs_fake_fcimodels PRIVATE "${ECS_LIBFRANKA_SOURCE_DIR}/src")
  add_library(ecs_fake_fci STATIC test/franka/fake_fci.cpp)
  target_include_directories(ecs_fake_fci PUBLIC test/franka "${ECS_LIBFRANKA_SOURCE_DIR}/common/include")
  target_link_libraries(ecs_fake_fci PUBLIC Eigen3::Eigen Poco::Net)
  add_executable(test_franka_arm test/franka/test_franka_arm.cpp)
  add_dependencies(test_franka_arm ecs_fake_fcimodels)
  target_link_libraries(test_franka_arm PRIVATE ecs_franka_arm ecs_fake_fci GTest::gtest_main)
  target_compile_definitions(test_franka_arm PRIVATE ECS_FAKE_FCIMODELS="$<TARGET_FILE:ecs_fake_fcimodels>")
  gtest_discover_tests(test_franka_arm PROPERTIES RUN_SERIAL TRUE)
  add_executable(fake_fci_server test/franka/fake_fci_server.cpp)  # tests/test_franka_bridge.py
  add_dependencies(fake_fci_server ecs_fake_fcimodels)
  target_link_libraries(fake_fci_server PRIVATE ecs_fake_fci)
endif()
