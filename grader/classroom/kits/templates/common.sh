# shellcheck shell=bash
# Shared by the kits' entry points (made by `grader kit`, docs/kits.md); sourced, not run.

# shader_folder DIR: DIR when it holds the shaders itself, else the one folder below DIR that holds them (a
# student who uploads a zipped folder); DIR again when several folders do (grader then says what is ambiguous).
shader_folder() {
  local top=$1 dirs
  if find "$top" -maxdepth 1 -type f \( -name '*.vert' -o -name '*.frag' -o -name '*.vs' -o -name '*.fs' \
       -o -name '*.glsl' \) | grep -q .; then
    printf '%s\n' "$top"
    return
  fi
  dirs=$(find "$top" -mindepth 2 -type f \( -name '*.vert' -o -name '*.frag' -o -name '*.vs' -o -name '*.fs' \
         -o -name '*.glsl' \) -not -path '*/__MACOSX/*' -printf '%h\n' | sort -u)
  if [ -n "$dirs" ] && [ "$(printf '%s\n' "$dirs" | wc -l)" -eq 1 ]; then
    printf '%s\n' "$dirs"
  else
    printf '%s\n' "$top"
  fi
}
