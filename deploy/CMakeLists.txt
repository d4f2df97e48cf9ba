# Installing the product (cmake --install) and packaging it as a Debian package (cpack -G DEB):
#   BINDIR: skill-server, skillctl, robot-agent, scara-sim
#   LIBDIR/skill-server/libskill-media.so (vision/media/CMakeLists.txt)
#   SKILL_PYTHON_INSTALL_DIR/skill_server (the Python client with its generated stubs, client/python)
#   SYSCONFDIR/skill-server/skill-server.yaml, the systemd unit, the service's sysusers.d entry,
#   bash completion, man pages (help2man, when installed).
# (skill-demo is not installed: it drives the programs of a build tree.)
set(programs skill-server skillctl robot-agent scara-sim)
install(TARGETS ${programs} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT runtime)

# The default configuration (the documented file, with the service's data directory) and the systemd unit, made
# at install time: their paths follow the prefix given then (cmake --install --prefix P, cpack's /usr), with the
# configuration in /etc for the prefix /usr as Debian has it.
file(READ ${CMAKE_CURRENT_SOURCE_DIR}/skill-server.yaml config_text)
string(REPLACE "data_dir: ./var" "data_dir: /var/lib/skill-server" config_text "${config_text}")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/skill-server.yaml.in "${config_text}")
install(CODE "
  if(CMAKE_INSTALL_PREFIX STREQUAL \"/usr\")
    set(SKILL_FULL_SYSCONFDIR /etc)
  else()
    set(SKILL_FULL_SYSCONFDIR \"\${CMAKE_INSTALL_PREFIX}/etc\")
  endif()
  set(SKILL_FULL_BINDIR \"\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_BINDIR}\")
  configure_file(${CMAKE_CURRENT_SOURCE_DIR}/package/skill-server.service.in
                 ${CMAKE_CURRENT_BINARY_DIR}/install/skill-server.service @ONLY)
  file(READ ${CMAKE_CURRENT_BINARY_DIR}/skill-server.yaml.in text)
  string(REPLACE \"#   skill-server --config deploy/skill-server.yaml\"
                 \"#   skill-server --config \${SKILL_FULL_SYSCONFDIR}/skill-server/skill-server.yaml\" text \"\${text}\")
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/install/skill-server.yaml \"\${text}\")
  file(INSTALL ${CMAKE_CURRENT_BINARY_DIR}/install/skill-server.yaml
       DESTINATION \"\${SKILL_FULL_SYSCONFDIR}/skill-server\")
  file(INSTALL ${CMAKE_CURRENT_BINARY_DIR}/install/skill-server.service
       DESTINATION \"\${CMAKE_INSTALL_PREFIX}/lib/systemd/system\")
" COMPONENT runtime)
install(FILES package/sysusers.conf DESTINATION lib/sysusers.d RENAME skill-server.conf COMPONENT runtime)
install(FILES package/skillctl.bash-completion DESTINATION ${CMAKE_INSTALL_DATADIR}/bash-completion/completions
        RENAME skillctl COMPONENT runtime)
foreach(alias skill-server robot-agent scara-sim)
  install(CODE "file(CREATE_LINK skillctl \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_DATADIR}/bash-completion/completions/${alias}\" SYMBOLIC)"
          COMPONENT runtime)
endforeach()

# Man pages from each program's --help and --version.
find_program(SKILL_HELP2MAN help2man)
if(SKILL_HELP2MAN)
  set(pages)
  foreach(p ${programs})
    set(page ${CMAKE_CURRENT_BINARY_DIR}/man/${p}.1)
    add_custom_command(OUTPUT ${page}
      COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_CURRENT_BINARY_DIR}/man
      COMMAND ${SKILL_HELP2MAN} --no-info --no-discard-stderr --section 1 --output ${page} $<TARGET_FILE:${p}>
      DEPENDS ${p}
      COMMENT "help2man ${p}"
      VERBATIM)
    list(APPEND pages ${page})
  endforeach()
  add_custom_target(man_pages ALL DEPENDS ${pages})
  install(FILES ${pages} DESTINATION ${CMAKE_INSTALL_MANDIR}/man1 COMPONENT runtime)
else()
  message(STATUS "help2man not found: no man pages (deploy/setup.sh installs it)")
endif()

# The Debian package.
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME skill-server)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_CONTACT "skill server maintainers <skill-server@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "peg-in-hole assembly skills learned from human demonstrations, over gRPC")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_INSTALL_PREFIX /usr)
# DESTDIR staging, so that /etc lands in the package and not on this machine.
set(CPACK_SET_DESTDIR ON)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_DEPENDS "python3, python3-grpcio, python3-protobuf, python3-numpy")
set(CPACK_DEBIAN_PACKAGE_CONTROL_EXTRA
    ${CMAKE_CURRENT_SOURCE_DIR}/package/postinst ${CMAKE_CURRENT_SOURCE_DIR}/package/prerm
    ${CMAKE_CURRENT_SOURCE_DIR}/package/postrm
    ${CMAKE_CURRENT_SOURCE_DIR}/package/conffiles)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
include(CPack)
