# Writes the man pages of the three programs from their own --help and
# --version (help2man), gzipped as Debian wants them:
#   cmake -DHELP2MAN=... -DOUT_DIR=... -DTILTBENCHD=... -DTILTBENCH=... -DTILTBENCH_SIM=... -DSOURCE_DIR=... -P man_pages.cmake
# tiltbench(1) also carries every command's own --help (its COMMANDS section),
# so `man tiltbench` says what `tiltbench sweep start --help` says.
file(MAKE_DIRECTORY "${OUT_DIR}")

function(run_help exe args out_var)
  execute_process(COMMAND ${exe} ${args} --help OUTPUT_VARIABLE text RESULT_VARIABLE rc ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "${exe} ${args} --help failed (${rc}): ${err}")
  endif()
  set(${out_var} "${text}" PARENT_SCOPE)
endfunction()

# The commands and their subcommands, as the CLI lists them.
run_help("${TILTBENCH}" "" top)
string(REGEX REPLACE ".*Subcommands:\n" "" rest "${top}")
string(REGEX REPLACE "\n\n.*" "" rest "${rest}")
string(REPLACE "\n" ";" lines "${rest}")
set(include "[COMMANDS]\nEach command's own help (\\fBtiltbench\\fR \\fICOMMAND\\fR \\fB--help\\fR).\n")
foreach(line IN LISTS lines)
  string(REGEX MATCH "^  ([a-z]+)" m "${line}")
  if(NOT CMAKE_MATCH_1)
    continue()
  endif()
  set(cmd "${CMAKE_MATCH_1}")
  run_help("${TILTBENCH}" "${cmd}" sub)
  string(REPLACE "${TILTBENCH}" "tiltbench" sub "${sub}")  # argv[0] as a person types it
  string(REPLACE "\\" "\\\\" sub "${sub}")
  string(APPEND include ".SS ${cmd}\n.nf\n${sub}\n.fi\n")
endforeach()
string(APPEND include "[FILES]\n.TP\n/etc/tiltbench/tiltbench.json\nThe station config (tiltbenchd(1)).\n"
  ".TP\n/var/lib/tiltbench/tiltbench.db\nThe station database (SQLite); \\fBtiltbench db backup\\fR copies it.\n"
  "[SEE ALSO]\ntiltbenchd(1), tiltbench-sim(1); /usr/share/doc/tiltbench/README.md\n")
file(WRITE "${OUT_DIR}/tiltbench.h2m" "${include}")

file(WRITE "${OUT_DIR}/tiltbenchd.h2m"
  "[FILES]\n.TP\n/etc/tiltbench/tiltbench.json\nThe station config; without it the embedded simulated bench runs. "
  "Keys that start with // are comments. Examples in /usr/share/doc/tiltbench/examples, device presets in /usr/share/tiltbench/devices.\n"
  ".TP\n/var/lib/tiltbench\nThe database and the API token (the service's StateDirectory).\n"
  "[SEE ALSO]\ntiltbench(1), tiltbench-sim(1), systemd.exec(5); /usr/share/doc/tiltbench/README.md\n")
file(WRITE "${OUT_DIR}/tiltbench-sim.h2m"
  "[SEE ALSO]\ntiltbenchd(1), tiltbench(1); /usr/share/doc/tiltbench/instruments.md\n")

foreach(pair "tiltbenchd|${TILTBENCHD}|the tiltbench test-station service"
             "tiltbench|${TILTBENCH}|input-axis misalignment of MEMS accelerometers from tilt sweeps"
             "tiltbench-sim|${TILTBENCH_SIM}|the simulated bench as Modbus TCP and RTU devices")
  string(REPLACE "|" ";" parts "${pair}")
  list(GET parts 0 name)
  list(GET parts 1 exe)
  list(GET parts 2 what)
  execute_process(COMMAND "${HELP2MAN}" --no-info --no-discard-stderr --section=1 --source=tiltbench
                          "--name=${what}" "--include=${OUT_DIR}/${name}.h2m" "--output=${OUT_DIR}/${name}.1" "${exe}"
                  RESULT_VARIABLE rc ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "help2man ${name}: ${err}")
  endif()
  # gzip -9n: no name or time stamp in the file (reproducible; lintian).
  execute_process(COMMAND gzip -9nf "${OUT_DIR}/${name}.1" RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "gzip ${name}.1 failed")
  endif()
endforeach()
