# Output of the builds: quiet by default (a build prints its results and its
# errors, not its command lines), every command line with `make V=1`.
ifeq ($(V),1)
Q :=
else
Q := @
MAKEFLAGS += --no-print-directory
endif
