find_package(SQLite3 REQUIRED)

# The migrations are data: db/migrations/NNN_name.sql, applied in order on
# PRAGMA user_version. They are compiled in as string literals.
include(${PROJECT_SOURCE_DIR}/cmake/embed_sql.cmake)
tiltbench_embed_sql(${CMAKE_CURRENT_BINARY_DIR}/migrations.cpp tiltbench::db kMigrations kMigrationCount ${CMAKE_CURRENT_SOURCE_DIR}/migrations)

# The records' one text rule (db/text.hpp), on its own: the config checks
# its names with it too. ICU: the Unicode character classes and NFC.
find_package(ICU REQUIRED COMPONENTS uc)
add_library(tiltbench_text STATIC src/text.cpp)
target_include_directories(tiltbench_text PUBLIC include)
target_link_libraries(tiltbench_text PRIVATE ICU::uc)

add_library(tiltbench_db STATIC src/store.cpp src/backup.cpp src/queries.cpp src/lot_statistics.cpp src/outbox.cpp src/determinations.cpp src/run_state.cpp src/records.cpp src/users.cpp src/chain.cpp src/certificates.cpp src/events.cpp ${CMAKE_CURRENT_BINARY_DIR}/migrations.cpp)
target_include_directories(tiltbench_db PUBLIC include)
find_package(PkgConfig REQUIRED)
pkg_check_modules(DB_SODIUM REQUIRED IMPORTED_TARGET libsodium)  # SHA-256 of the chain (db/src/chain.cpp)
target_link_libraries(tiltbench_db PUBLIC tiltbench_text PRIVATE SQLite::SQLite3 PkgConfig::DB_SODIUM)
