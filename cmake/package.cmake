# Install rules and the Debian package (CPack's DEB generator).
#   cmake -S . -B build && cmake --build build && (cd build && cpack)   ->  build/tiltbench_<version>_amd64.deb
# (the tested build of .ci/configure, -O2, stripped; GCC 12 at -O3 warns falsely in libstdc++).
# .ci/package builds it, checks it with lintian and installs it into a clean
# Debian 12 root (tools/package-check), then boots that root under systemd
# (tools/systemd-check).
# A system service: /usr unless asked otherwise (the unit runs /usr/bin/tiltbenchd).
if(CMAKE_INSTALL_PREFIX_INITIALIZED_TO_DEFAULT)
  set(CMAKE_INSTALL_PREFIX /usr CACHE PATH "Install prefix" FORCE)
endif()
include(GNUInstallDirs)  # with the prefix /usr: /usr/bin, /etc, /usr/share

install(TARGETS tiltbenchd tiltbench tiltbench-sim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# systemd, udev and modprobe files go under /usr/lib, where Debian's packages put them.
set(tiltbench_libdir "lib")
install(FILES systemd/tiltbenchd.service systemd/tiltbench-central.service systemd/tiltbench-backup.service systemd/tiltbench-backup.timer
        DESTINATION ${tiltbench_libdir}/systemd/system)
install(FILES systemd/tiltbench.sysusers DESTINATION ${tiltbench_libdir}/sysusers.d RENAME tiltbench.conf)
install(FILES systemd/tiltbench.tmpfiles DESTINATION ${tiltbench_libdir}/tmpfiles.d RENAME tiltbench.conf)
install(FILES systemd/60-tiltbench.rules DESTINATION ${tiltbench_libdir}/udev/rules.d)
install(FILES systemd/modprobe.d/tiltbench-mcp2221.conf DESTINATION ${tiltbench_libdir}/modprobe.d)

# The station config: a conffile (dpkg keeps a lab's edits across upgrades).
install(FILES config/tiltbench.json DESTINATION ${CMAKE_INSTALL_FULL_SYSCONFDIR}/tiltbench)

# Device presets (register maps) where tiltbenchd and tiltbench-sim look for them.
file(GLOB tiltbench_presets CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/config/devices/*.json)
install(FILES ${tiltbench_presets} DESTINATION ${CMAKE_INSTALL_DATADIR}/tiltbench/devices)

# Documentation, examples, the Debian copyright and changelog.
set(tiltbench_docdir ${CMAKE_INSTALL_DATADIR}/doc/tiltbench)
install(FILES README.md docs/instruments.md docs/metrology.md DESTINATION ${tiltbench_docdir})
install(DIRECTORY docs/screenshots DESTINATION ${tiltbench_docdir})
install(DIRECTORY docs/schema DESTINATION ${tiltbench_docdir})  # the event messages' JSON Schema and examples (issue 33)
file(GLOB tiltbench_examples CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/config/examples/*)
install(FILES ${tiltbench_examples} DESTINATION ${tiltbench_docdir}/examples)
install(FILES packaging/debian/copyright DESTINATION ${tiltbench_docdir})
string(TIMESTAMP tiltbench_changelog_date "%a, %d %b %Y %H:%M:%S +0000" UTC)  # SOURCE_DATE_EPOCH when set
configure_file(packaging/debian/changelog.in ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian @ONLY)
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian.gz
  COMMAND gzip -9nc ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian > ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian.gz
  DEPENDS ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian)
add_custom_target(tiltbench_changelog ALL DEPENDS ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian.gz)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/changelog.Debian.gz DESTINATION ${tiltbench_docdir}
        RENAME changelog.gz)  # a native package (no Debian revision)

# Man pages, from each program's --help (help2man, when installed).
find_program(HELP2MAN help2man)
if(HELP2MAN AND NOT TILTBENCH_SANITIZE AND NOT TILTBENCH_FUZZ)  # not from the sanitizer builds' programs
  set(man_dir ${CMAKE_CURRENT_BINARY_DIR}/man)
  set(man_pages ${man_dir}/tiltbenchd.1.gz ${man_dir}/tiltbench.1.gz ${man_dir}/tiltbench-sim.1.gz)
  add_custom_command(OUTPUT ${man_pages}
    COMMAND ${CMAKE_COMMAND} -DHELP2MAN=${HELP2MAN} -DOUT_DIR=${man_dir} -DTILTBENCHD=$<TARGET_FILE:tiltbenchd>
            -DTILTBENCH=$<TARGET_FILE:tiltbench> -DTILTBENCH_SIM=$<TARGET_FILE:tiltbench-sim>
            -P ${PROJECT_SOURCE_DIR}/cmake/man_pages.cmake
    DEPENDS tiltbenchd tiltbench tiltbench-sim ${PROJECT_SOURCE_DIR}/cmake/man_pages.cmake
    COMMENT "man pages from --help (help2man)")
  add_custom_target(tiltbench_man ALL DEPENDS ${man_pages})
  install(FILES ${man_pages} DESTINATION ${CMAKE_INSTALL_MANDIR}/man1)
else()
  message(STATUS "help2man not found: no man pages (apt-get install help2man)")
endif()

# ---- the .deb ---------------------------------------------------------------------------------
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME tiltbench)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "tiltbench developers <tiltbench@example.org>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "MEMS accelerometer input-axis misalignment test station")
# The long description; CPack puts the summary above it and indents it.
set(CPACK_DEBIAN_PACKAGE_DESCRIPTION
  "tiltbenchd runs a tilt bench under systemd: it sweeps the devices under test
through -110..+90 degrees in gravity (a motorized fixture, or an operator
prompted on a web page), samples accelerometers and an inclinometer over
Modbus RTU/TCP or USB HID, fits every misalignment estimator of Bhan et al.
(2015) and keeps every point, estimate and verdict in SQLite for lot tracking.

tiltbench is its command line: sweeps, prompts, device history, lot
statistics, certificates, backups, and offline analysis of CSV files.
tiltbench-sim serves a simulated bench as Modbus devices.")
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)  # tiltbench_<version>_<arch>.deb
set(CPACK_DEBIAN_PACKAGE_RELEASE "")
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_HOMEPAGE "https://tiltbench.example.org/")
# The libraries' packages from dpkg-shlibdeps, and what the unit and scripts run.
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "systemd (>= 247), init-system-helpers (>= 1.54), procps")
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "udev")
set(CPACK_DEBIAN_PACKAGE_SUGGESTS "chromium, librsvg2-bin, sqlite3")  # certificate --pdf, plot --png, a look inside
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
  ${PROJECT_SOURCE_DIR}/packaging/debian/conffiles ${PROJECT_SOURCE_DIR}/packaging/debian/postinst
  ${PROJECT_SOURCE_DIR}/packaging/debian/prerm ${PROJECT_SOURCE_DIR}/packaging/debian/postrm)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION TRUE)
set(CPACK_PACKAGING_INSTALL_PREFIX ${CMAKE_INSTALL_PREFIX})
set(CPACK_STRIP_FILES ON)
set(CPACK_SOURCE_IGNORE_FILES "/build.*/;/\\\\.git/;/node_modules/")
include(CPack)
