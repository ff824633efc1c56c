# A cmor-hil campaign split over a GitHub Actions matrix: each job runs one share
# (`--partition K/N`), the last job merges the shares into the summary the unsplit campaign
# would have written, byte for byte. Drop it into .github/workflows/ and set SHARES and the
# matrix to the same N.
#
# Checked by harness/tests/campaign.rs: it reads this file, runs every `run:` step of
# each matrix job (after checkout and the toolchain, which it has) and of the merge job, and
# compares the merged campaign.json with an unsplit run's.
name: cmor-hil campaign

on:
  workflow_dispatch:
  schedule:
    - cron: "0 2 * * *"

env:
  SHARES: 4

jobs:
  share:
    runs-on: ubuntu-latest
    strategy:
      # A failing run fails its share (exit status 1); the other shares still run.
      fail-fast: false
      matrix:
        share: [1, 2, 3, 4]
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
      - name: Build the harness
        run: |
          cargo build --release --locked -p cmor-harness --bin harness
          echo "$PWD/target/release" >> "$GITHUB_PATH"
      - name: Run share ${{ matrix.share }}
        run: harness campaign scenarios --partition "${{ matrix.share }}/$SHARES" --out "share-${{ matrix.share }}"
      - uses: actions/upload-artifact@v4
        # Kept when runs failed: the merge lists them.
        if: always()
        with:
          name: share-${{ matrix.share }}
          path: share-${{ matrix.share }}/campaign.json

  merge:
    needs: share
    if: always()
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: dtolnay/rust-toolchain@stable
      - uses: actions/download-artifact@v4
        with:
          pattern: share-*
      - name: Build the harness
        run: |
          cargo build --release --locked -p cmor-harness --bin harness
          echo "$PWD/target/release" >> "$GITHUB_PATH"
      - name: Merge the shares
        # Refuses a missing or repeated share, or one of another campaign; exit status 1 if
        # any run failed.
        run: harness campaign merge share-*/campaign.json --out campaign
      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: campaign
          path: campaign/
