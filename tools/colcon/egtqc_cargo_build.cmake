# egtqc_cargo_build.cmake: the build step of egtqc_cargo_install() (egtqc_cargo.cmake), run as
# `cmake -DCARGO=... -DROOT=... -DPROFILE=... -DTARGET_DIR=... -DPACKAGES=a,b -DBINS=x,y
# -DOUT_DIR=... -P egtqc_cargo_build.cmake` in the workspace root.
#
# 1. the target dir: TARGET_DIR, else cargo's own for the workspace (`cargo metadata`), asked
#    now rather than at configure time so a changed CARGO_TARGET_DIR is followed;
# 2. `cargo build --profile PROFILE --locked -p <each of PACKAGES> --bins --target-dir <it>`
#    from the workspace root, so its .cargo/config.toml applies (cargo reads config from the
#    current folder, not from --manifest-path);
# 3. OUT_DIR/<bin> for each of BINS: a hard link to (or, across file systems, a copy of) the
#    fresh binary, which the install rules copy into lib/<package>/.

cmake_minimum_required(VERSION 3.19)

foreach(var CARGO ROOT PROFILE PACKAGES BINS OUT_DIR)
  if("${${var}}" STREQUAL "")
    message(FATAL_ERROR "egtqc_cargo_build.cmake: -D${var}=... is required")
  endif()
endforeach()
string(REPLACE "," ";" PACKAGES "${PACKAGES}")
string(REPLACE "," ";" BINS "${BINS}")
set(manifest "${ROOT}/Cargo.toml")

set(target_dir "${TARGET_DIR}")
if(target_dir STREQUAL "")
  execute_process(
    COMMAND "${CARGO}" metadata --format-version 1 --no-deps --manifest-path "${manifest}"
    WORKING_DIRECTORY "${ROOT}"
    OUTPUT_VARIABLE metadata
    RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "egtqc: `cargo metadata` in ${ROOT} failed (${rc})")
  endif()
  string(JSON target_dir GET "${metadata}" target_directory)
endif()

set(args build --profile "${PROFILE}" --locked --manifest-path "${manifest}"
  --target-dir "${target_dir}" --bins)
foreach(pkg IN LISTS PACKAGES)
  list(APPEND args -p "${pkg}")
endforeach()
execute_process(
  COMMAND "${CARGO}" ${args}
  WORKING_DIRECTORY "${ROOT}"
  COMMAND_ECHO STDOUT
  RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "egtqc: cargo build failed (${rc}); see its output above")
endif()

# The folder of a profile's artifacts: `dev` builds into debug/, every other profile into its name.
if(PROFILE STREQUAL "dev" OR PROFILE STREQUAL "test")
  set(profile_dir debug)
elseif(PROFILE STREQUAL "bench")
  set(profile_dir release)
else()
  set(profile_dir "${PROFILE}")
endif()
file(MAKE_DIRECTORY "${OUT_DIR}")
foreach(bin IN LISTS BINS)
  set(src "${target_dir}/${profile_dir}/${bin}")
  if(NOT EXISTS "${src}")
    message(FATAL_ERROR "egtqc: cargo built no ${src}")
  endif()
  file(REMOVE "${OUT_DIR}/${bin}")
  file(CREATE_LINK "${src}" "${OUT_DIR}/${bin}" COPY_ON_ERROR)
endforeach()
