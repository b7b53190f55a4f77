find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(test_estimators
  estimators/test_sweep.cpp
  estimators/test_noiseless.cpp
  estimators/test_estimator_details.cpp
  estimators/test_monte_carlo.cpp
  estimators/test_metrology_gates.cpp
  estimators/test_crb_reversal_stackup.cpp
  estimators/test_hostile_input.cpp
)
target_include_directories(test_estimators PRIVATE support)
target_link_libraries(test_estimators PRIVATE tiltbench_estimators Eigen3::Eigen GTest::gtest_main)  # Eigen: the tests' own reference fits
gtest_discover_tests(test_estimators DISCOVERY_TIMEOUT 60)

add_executable(test_plots plots/test_plots.cpp)
target_include_directories(test_plots PRIVATE support)
target_link_libraries(test_plots PRIVATE tiltbench_plots tiltbench_db GTest::gtest_main)
gtest_discover_tests(test_plots DISCOVERY_TIMEOUT 60)

add_executable(test_config config/test_stackup_file.cpp config/test_station.cpp)
target_link_libraries(test_config PRIVATE tiltbench_config GTest::gtest_main)
target_include_directories(test_config PRIVATE support)
target_compile_definitions(test_config PRIVATE TILTBENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(test_config DISCOVERY_TIMEOUT 60)

find_package(SQLite3 REQUIRED)
add_executable(test_daemon daemon/test_csv.cpp daemon/test_analyze_cli.cpp daemon/test_engine.cpp daemon/test_engine_faults.cpp
  daemon/test_reversal.cpp daemon/test_campaign.cpp daemon/test_determinations.cpp
  daemon/test_tumble.cpp
  daemon/test_plan.cpp
  daemon/test_requests.cpp daemon/test_http_server.cpp daemon/test_json_writer.cpp daemon/test_log.cpp daemon/test_answer_cache.cpp
  daemon/test_events.cpp)
target_include_directories(test_daemon PRIVATE support ${PROJECT_SOURCE_DIR}/daemon/api)
find_package(spdlog REQUIRED)
target_link_libraries(test_daemon PRIVATE tiltbench_daemon nlohmann_json::nlohmann_json SQLite::SQLite3 spdlog::spdlog
  GTest::gtest_main)
target_compile_definitions(test_daemon PRIVATE
  TILTBENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  TILTBENCH_CLI="$<TARGET_FILE:tiltbench>")
add_dependencies(test_daemon tiltbench)
gtest_discover_tests(test_daemon DISCOVERY_TIMEOUT 60)

add_executable(test_drivers drivers/test_sim.cpp)
target_link_libraries(test_drivers PRIVATE tiltbench_drivers tiltbench_estimators GTest::gtest_main)
target_include_directories(test_drivers PRIVATE support)
gtest_discover_tests(test_drivers DISCOVERY_TIMEOUT 60)
target_sources(test_drivers PRIVATE drivers/test_modbus.cpp drivers/test_prompt.cpp drivers/test_hid.cpp)
target_include_directories(test_drivers PRIVATE support)
target_compile_definitions(test_drivers PRIVATE
  TILTBENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  TILTBENCH_SIM="$<TARGET_FILE:tiltbench-sim>")
add_dependencies(test_drivers tiltbench-sim)

add_executable(test_db db/test_store.cpp db/test_records.cpp db/test_crash.cpp db/test_chain.cpp db/test_lot_outliers.cpp db/test_lot_summary.cpp)
target_include_directories(test_db PRIVATE support)
target_compile_definitions(test_db PRIVATE TILTBENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(test_db PRIVATE tiltbench_db tiltbench_central SQLite::SQLite3 GTest::gtest_main)  # central: station_history.hpp
gtest_discover_tests(test_db DISCOVERY_TIMEOUT 60)

find_package(PkgConfig REQUIRED)
pkg_check_modules(TEST_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
add_executable(test_integration integration/test_daemon_http.cpp integration/test_daemon_http_limits.cpp integration/test_daemon_faults.cpp
  integration/test_cli_remote.cpp integration/test_cli_prompt.cpp integration/test_daemon_records.cpp
  integration/test_daemon_determinations.cpp
  integration/test_daemon_pages.cpp integration/test_db_backup.cpp integration/test_metrics.cpp
  integration/test_daemon_service.cpp integration/test_daemon_replication.cpp integration/test_daemon_people.cpp
  integration/test_daemon_certificates.cpp integration/test_daemon_config_changes.cpp integration/test_daemon_publish.cpp)
target_include_directories(test_integration PRIVATE support ${PROJECT_SOURCE_DIR}/daemon/api)
pkg_check_modules(TEST_MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)
find_package(OpenSSL REQUIRED)  # the webhook receiver's own HMAC (tests/support/webhook_receiver.hpp)
target_link_libraries(test_integration PRIVATE tiltbench_daemon PkgConfig::TEST_HTTPLIB PkgConfig::TEST_MOSQUITTO OpenSSL::Crypto
  SQLite::SQLite3 GTest::gtest_main)
target_compile_definitions(test_integration PRIVATE TILTBENCHD="$<TARGET_FILE:tiltbenchd>"
  TILTBENCH_SIM="$<TARGET_FILE:tiltbench-sim>" TILTBENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  TILTBENCH_CLI="$<TARGET_FILE:tiltbench>")
add_dependencies(test_integration tiltbenchd tiltbench-sim tiltbench)
gtest_discover_tests(test_integration DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

# The lab database on a real PostgreSQL server of each test's own (Debian postgresql-15).
add_executable(test_central central/test_pg.cpp central/test_replication.cpp central/test_lab.cpp central/test_lab_summary.cpp)
target_include_directories(test_central PRIVATE support)
target_link_libraries(test_central PRIVATE tiltbench_central tiltbench_db SQLite::SQLite3 GTest::gtest_main)
gtest_discover_tests(test_central DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)

# The house rules on the source tree (not tests/ nor bench/): no function over
# 100 lines, no file over 800 (tools/house-rules, with universal-ctags).
add_test(NAME house_rules.no_function_over_100_lines_no_file_over_800
  COMMAND bash ${PROJECT_SOURCE_DIR}/tools/house-rules ${PROJECT_SOURCE_DIR})

# The backup timer and its service pass systemd-analyze verify (with the built CLI).
add_test(NAME systemd.backup_units_verify
  COMMAND bash -c "d='${CMAKE_CURRENT_BINARY_DIR}/backup-units' && mkdir -p \"$d\" && sed 's|/usr/bin/tiltbench|$<TARGET_FILE:tiltbench>|' '${PROJECT_SOURCE_DIR}/systemd/tiltbench-backup.service' > \"$d/tiltbench-backup.service\" && cp '${PROJECT_SOURCE_DIR}/systemd/tiltbench-backup.timer' \"$d/\" && systemd-analyze verify \"$d/tiltbench-backup.timer\" \"$d/tiltbench-backup.service\"")

# The unit file passes systemd-analyze verify (with ExecStart at the built daemon; its
# man page is checked where it is installed, by tools/systemd-check).
add_test(NAME systemd.unit_verifies
  COMMAND bash -c "sed 's|/usr/bin/tiltbenchd|$<TARGET_FILE:tiltbenchd>|' '${PROJECT_SOURCE_DIR}/systemd/tiltbenchd.service' > '${CMAKE_CURRENT_BINARY_DIR}/tiltbenchd.service' && systemd-analyze verify --man=no '${CMAKE_CURRENT_BINARY_DIR}/tiltbenchd.service'")

# The lab database's read API unit: it verifies and is as hardened as the station's.
add_test(NAME systemd.central_unit_verifies
  COMMAND bash -c "sed 's|/usr/bin/tiltbenchd|$<TARGET_FILE:tiltbenchd>|' '${PROJECT_SOURCE_DIR}/systemd/tiltbench-central.service' > '${CMAKE_CURRENT_BINARY_DIR}/tiltbench-central.service' && systemd-analyze verify --man=no '${CMAKE_CURRENT_BINARY_DIR}/tiltbench-central.service'")
add_test(NAME systemd.central_unit_exposure_at_most_2
  COMMAND systemd-analyze security --offline=yes --threshold=20 ${PROJECT_SOURCE_DIR}/systemd/tiltbench-central.service)

# The unit's hardening: systemd's own exposure score at most 2.0 ("OK"); it
# was 8.3 before issue 16. Each line is checked not to break serial, the
# database or the API by tools/systemd-check under a booted systemd (.ci/package).
add_test(NAME systemd.unit_exposure_at_most_2
  COMMAND systemd-analyze security --offline=yes --threshold=20 ${PROJECT_SOURCE_DIR}/systemd/tiltbenchd.service)

# The station web page in Debian's Chromium, driven by playwright-core against
# the real tiltbenchd, checked by axe-core (tests/web; .ci/setup installs its
# packages from package-lock.json). Screenshots in build/screenshots.
find_program(NODE node)
if(NODE)
  add_test(NAME web.station_page COMMAND ${NODE} --test --test-reporter=spec ${PROJECT_SOURCE_DIR}/tests/web/station.test.mjs)
  set_tests_properties(web.station_page PROPERTIES TIMEOUT 600
    ENVIRONMENT "TILTBENCHD=$<TARGET_FILE:tiltbenchd>;TILTBENCH_SCREENSHOTS=${PROJECT_BINARY_DIR}/screenshots")
  # The bench screen at 1024x600 by touch: a reversal pair, a two-axis campaign, a live run.
  add_test(NAME web.bench_screen COMMAND ${NODE} --test --test-reporter=spec ${PROJECT_SOURCE_DIR}/tests/web/bench.test.mjs)
  set_tests_properties(web.bench_screen PROPERTIES TIMEOUT 600
    ENVIRONMENT "TILTBENCHD=$<TARGET_FILE:tiltbenchd>;TILTBENCH_SCREENSHOTS=${PROJECT_BINARY_DIR}/screenshots")
else()
  add_test(NAME web.station_page COMMAND sh -c "echo 'node is not installed (.ci/setup installs nodejs)'; exit 1")
  add_test(NAME web.bench_screen COMMAND sh -c "echo 'node is not installed (.ci/setup installs nodejs)'; exit 1")
endif()

# The event messages' JSON Schema (docs/schema, issue 33): every example
# validates, and a message made wrong in each of three ways is refused.
add_test(NAME schema.every_event_example_validates
  COMMAND bash -c "python3 '${PROJECT_SOURCE_DIR}/tools/validate-events' '${PROJECT_SOURCE_DIR}'/docs/schema/examples/*.json")
add_test(NAME schema.a_wrong_message_is_refused
  COMMAND bash -c "d='${CMAKE_CURRENT_BINARY_DIR}/schema-wrong' && mkdir -p \"$d\" && e='${PROJECT_SOURCE_DIR}/docs/schema/examples' && python3 -c \"import json,sys; m=json.load(open('$e/determination.json')); m['data']['value_deg']='0.39'; print(json.dumps(m)); m=json.load(open('$e/determination.json')); m['data'].pop('serial'); print(json.dumps(m)); m=json.load(open('$e/run_end.json')); m['event']='sweep_end'; print(json.dumps(m))\" > \"$d/wrong.jsonl\" && python3 '${PROJECT_SOURCE_DIR}/tools/validate-events' \"$d/wrong.jsonl\" > \"$d/out.txt\"; rc=$?; cat \"$d/out.txt\"; [ $rc -eq 1 ] && grep -q '3 message(s), 3 invalid' \"$d/out.txt\"")

# The events and their messages on a real SQLite file (issue 33).
add_executable(test_publish publish/test_messages.cpp)
target_include_directories(test_publish PRIVATE support)
target_compile_definitions(test_publish PRIVATE TILTBENCH_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(test_publish PRIVATE tiltbench_publish tiltbench_db nlohmann_json::nlohmann_json SQLite::SQLite3 PkgConfig::TEST_HTTPLIB
  GTest::gtest_main)
gtest_discover_tests(test_publish DISCOVERY_TIMEOUT 60)
