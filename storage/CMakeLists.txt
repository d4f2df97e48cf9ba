# The skill library: schema and migrations, typed stores of skill.v1 records, durable writes, on SQLite (the
# embedded default) or PostgreSQL (libpq). Depends on proto only (and SQLite and libpq, privately: <sqlite3.h> and
# <libpq-fe.h> stay out of the public headers).
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBPQ REQUIRED IMPORTED_TARGET GLOBAL libpq)  # GLOBAL: the storage tests reach it too

file(GLOB storage_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(skill_storage STATIC ${storage_sources})
add_library(skill::storage ALIAS skill_storage)
target_include_directories(skill_storage PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(skill_storage PUBLIC skill::proto skill::core PRIVATE SQLite::SQLite3 PkgConfig::LIBPQ OpenSSL::Crypto skill::options)
