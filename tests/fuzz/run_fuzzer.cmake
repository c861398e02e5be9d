# Runs one fuzz target for ctest: its whole output goes to LOG (every NEW input would bury the
# result), the summary and, on failure, the report's tail to the test's output.
#   cmake -DFUZZER=... -DSECONDS=... -DCORPUS=dir -DSEEDS=dir|dir -DARTIFACTS=dir/ -DLOG=file -P run_fuzzer.cmake
string(REPLACE "|" ";" seeds "${SEEDS}")
execute_process(
  COMMAND "${FUZZER}" -max_total_time=${SECONDS} -rss_limit_mb=2048 -timeout=10 -print_final_stats=1
          -artifact_prefix=${ARTIFACTS} "${CORPUS}" ${seeds}
  OUTPUT_FILE "${LOG}" ERROR_FILE "${LOG}"
  RESULT_VARIABLE rc)
# Read as strings, not CMake lists: a report's brackets would stop ';' from splitting a list.
file(STRINGS "${LOG}" summary REGEX "^(INFO: seed corpus|#[0-9]+[ \t]+(INITED|DONE)|stat::|Done [0-9]+ runs)")
string(REPLACE ";" "\n" summary "${summary}")
file(GLOB corpus_files "${CORPUS}/*")
list(LENGTH corpus_files corpus_count)
message("${summary}\ncorpus: ${corpus_count} inputs in ${CORPUS}\nfull log: ${LOG}")
if(NOT rc EQUAL 0)
  # From the sanitizer's or libFuzzer's report on (its first lines name the bug), else the end.
  file(READ "${LOG}" log)
  string(LENGTH "${log}" size)
  set(from -1)
  foreach(marker "runtime error:" "==ERROR: " "ERROR: libFuzzer")
    string(FIND "${log}" "${marker}" at)
    if(at GREATER_EQUAL 0 AND (from LESS 0 OR at LESS from))
      set(from ${at})
    endif()
  endforeach()
  if(from LESS 0)
    math(EXPR from "${size} - 8000")
  else()
    math(EXPR from "${from} - 300")
  endif()
  if(from LESS 0)
    set(from 0)
  endif()
  string(SUBSTRING "${log}" ${from} 12000 log)
  message("...\n${log}\n...")
  message(FATAL_ERROR "${FUZZER} exited with ${rc}: a crash, leak, timeout or out-of-memory input (reproducer in ${ARTIFACTS})")
endif()
