# The station web page's assets (web/assets), compiled into the binary: no
# CDN, no files to install, the page works with the lab offline.
set(web_assets index.html app.js bench.js desk.js style.css)
set(web_sources)
foreach(a ${web_assets})
  list(APPEND web_sources ${CMAKE_CURRENT_SOURCE_DIR}/assets/${a})
endforeach()
string(REPLACE ";" "," web_asset_list "${web_assets}")
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/assets.cpp
  COMMAND ${CMAKE_COMMAND} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/assets.cpp -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/assets
          -DFILES=${web_asset_list} -P ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  DEPENDS ${web_sources} ${CMAKE_CURRENT_SOURCE_DIR}/embed.cmake
  COMMENT "Embedding the web page's assets" VERBATIM)
add_library(tiltbench_web STATIC ${CMAKE_CURRENT_BINARY_DIR}/assets.cpp src/web.cpp)
target_include_directories(tiltbench_web PUBLIC include)
